"""What to generate: the dataset size, resolution, variants and seed, as plain dataclasses.

A config is plain data (ints, floats, strings, tuples), so it round-trips through JSON: the
manifest of a generated folder records it, and a folder is reused only if its recorded config
equals the requested one (``HumansConfig.to_dict`` is the comparison key). The configs of the
test split's benchmarks, :class:`PartialConfig` and :class:`ScanConfig`, live in
:mod:`rfmnet.data.humans.benchmark_config` and are re-exported here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from rfmnet.data.humans.benchmark_config import (  # re-exported: imported from here too
    NULL_SUFFIX,
    PARTIAL_KINDS,
    SCAN_SUFFIXES,
    PartialConfig,
    ScanConfig,
    check_no_clash,
)
from rfmnet.data.humans.poses import POSE_SETS
from rfmnet.errors import ConfigError

#: Bumped whenever a change in the generator changes the files it writes for a given config.
GENERATOR_VERSION = 2

VARIANT_KINDS = ("iso", "dense", "qes", "mc", "cloud")

#: Topologies of anny's alternative meshes that are watertight and usable here.
#: ``legacy_default`` fails to build in anny 0.6.2; the collapsed ones are coarser ``notoes``.
KNOWN_TOPOLOGIES = ("notoes", "notoes_collapse3pc", "notoes_collapse5pc", "notoes_collapse10pc")


@dataclass(frozen=True)
class VariantConfig:
    """One re-discretization of the test split, written to the sibling dataset ``<name><suffix>``.

    Kinds (as in Table 2 of the paper, after the FAUST discretization benchmark):

    - ``iso``: isotropic remeshing to ``target_vertices`` (another density than the base one).
    - ``dense``: the base remeshing, refined (midpoint subdivision, ``refine_levels`` times)
      inside ``n_regions`` random balls covering about ``region_fraction`` of the area each.
    - ``qes``: the template refined once, then quadric-error simplification to
      ``target_vertices``.
    - ``mc``: marching cubes on a signed-distance grid whose cells give about
      ``target_vertices`` vertices (largest component kept).
    - ``cloud``: ``target_vertices`` points sampled uniformly by area on the posed surface
      (an OFF file with no faces).

    Attributes:
        suffix: folder suffix, e.g. ``"_iso2k"`` gives ``HUMANS_iso2k``.
        kind: one of ``VARIANT_KINDS``.
        target_vertices: vertex (or point) count aimed at; ``None`` uses the base target.
        n_regions: ``dense`` only: number of refined regions.
        region_fraction: ``dense`` only: area fraction of each region.
        refine_levels: ``dense`` only: midpoint subdivisions inside the regions.
    """

    suffix: str
    kind: str
    target_vertices: int | None = None
    n_regions: int = 3
    region_fraction: float = 0.02
    refine_levels: int = 2

    def validate(self) -> None:
        """Raise ``ConfigError`` when the variant cannot work."""
        if self.kind not in VARIANT_KINDS:
            raise ConfigError(
                f"variant {self.suffix!r}: unknown kind {self.kind!r}; use one of {VARIANT_KINDS}"
            )
        if not self.suffix or "/" in self.suffix or self.suffix.strip() != self.suffix:
            raise ConfigError(f"variant suffix {self.suffix!r} must be a non-empty folder suffix")
        if self.target_vertices is not None and self.target_vertices < 200:
            raise ConfigError(
                f"variant {self.suffix!r}: target_vertices={self.target_vertices} is too low "
                "(use at least 200)"
            )
        if self.n_regions < 1 or not 0 < self.region_fraction < 0.5 or self.refine_levels < 1:
            raise ConfigError(
                f"variant {self.suffix!r}: dense refinement needs n_regions >= 1, "
                "0 < region_fraction < 0.5 and refine_levels >= 1"
            )


DEFAULT_VARIANTS: tuple[VariantConfig, ...] = (
    VariantConfig("_iso2k", "iso", 2000),
    VariantConfig("_iso8k", "iso", 8000),
    VariantConfig("_dense", "dense"),
    VariantConfig("_qes", "qes"),
    VariantConfig("_mc", "mc"),
    VariantConfig("_cloud", "cloud"),
)


#: fields added after generator version 2's folders, with the value that changes nothing: left out
#: of the manifest's config at that value, so the folders written before them stay complete
_ADDED_LATER = {
    "children": 0,
    "child_min_age": 4.0,
    "child_max_age": 11.0,
    "partial": None,
    "scan": None,
    "poses": "standard",
    "train_children": 0,
}
#: the same for the fields of ``partial`` (PartialConfig) and ``scan`` (ScanConfig)
_BENCHMARK_ADDED_LATER = {"partial": {"train_copies": 0}, "scan": {"val_copies": 0}}


@dataclass(frozen=True)
class HumansConfig:
    """Size, resolution and randomness of a generated human dataset.

    Shapes are ``s{subject:02d}_p{pose:02d}``: training subjects come first, then test subjects,
    then validation subjects; likewise for poses. The training split is every training subject in
    every training pose, the test split every test subject in every test pose, the validation
    split every validation subject in every validation pose: the three share no subject and no
    pose, so model selection on the validation split learns nothing about the test shapes.
    (Validation subjects and poses are numbered after the test ones so that the training and
    test shapes are those of generator version 1, byte for byte.)

    Attributes:
        n_train_subjects: number of training bodies.
        n_test_subjects: number of test bodies.
        n_train_poses: number of training poses (each worn by every training subject).
        n_test_poses: number of test poses (each worn by every test subject).
        n_val_subjects: number of validation bodies (0 with ``n_val_poses=0``: no validation
            split).
        n_val_poses: number of validation poses (each worn by every validation subject).
        target_vertices: vertex count aimed at by the isotropic remeshing (within ~10%).
        variants: re-discretizations of the test split (sibling datasets).
        seed: every random choice (bodies, poses, jitter, variants) derives from it.
        topology: anny mesh topology of the template (``"notoes"``: 12,272 vertices).
        name: dataset folder name under the data root.
        min_age: youngest morphological age of the sampled adults (years).
        max_age: oldest morphological age (years).
        children: non-isometric benchmark: the last ``children`` subjects of the test split, and
            of the validation split, are children (morphological ages uniform in
            ``[child_min_age, child_max_age]``) instead of adults; training stays adult. ``0``
            (default): every subject is an adult, the folders of earlier versions byte for byte.
        train_children: the last ``train_children`` training subjects are children too (ages as
            above), for a model that should map children; ``0`` (default): adult training.
        child_min_age: youngest child (years).
        child_max_age: oldest child (years).
        partial: the partial benchmark (``<name>_null``, ``<name>_cuts``, ``<name>_holes``: the
            test split's, with ``train_copies`` also the training and validation splits'; see
            :class:`PartialConfig`), or ``None`` (default: none). The dataset and its variants
            do not depend on it: its own manifests record it.
        scan: the scan-like benchmark of the test split (``<name>_scan``, ``<name>_scan_ref``,
            ``<name>_scan_null``; see :class:`ScanConfig`), or ``None`` (default: none);
            independent of the dataset and of ``partial`` as ``partial`` is.
        poses: the pose families (``rfmnet.data.humans.poses.POSE_SETS``): ``standard``
            (default; every dataset made before ``scanned``, byte for byte) or ``scanned`` (the
            standard families and seven more of the postures people are scanned in: hands on
            hips or head, arms crossed, crouching, touching the toes, a raised knee, a twisted
            torso with the hands in front).
        remesh_iterations: iterations of the isotropic remeshing.
        max_surface_distance: the remeshing rejects edits that move the surface further than
            this fraction of the target edge length.
        max_attempts: per shape, how many poses (each re-jittered and more spread) to try before
            giving up when poses self-intersect or a remeshing is not watertight.
    """

    n_train_subjects: int = 8
    n_test_subjects: int = 4
    n_train_poses: int = 10
    n_test_poses: int = 5
    n_val_subjects: int = 3
    n_val_poses: int = 3
    target_vertices: int = 5000
    variants: tuple[VariantConfig, ...] = field(default=DEFAULT_VARIANTS)
    seed: int = 0
    topology: str = "notoes"
    name: str = "HUMANS"
    min_age: float = 18.0
    max_age: float = 70.0
    children: int = 0
    train_children: int = 0
    child_min_age: float = 4.0
    child_max_age: float = 11.0
    partial: PartialConfig | None = None
    scan: ScanConfig | None = None
    poses: str = "standard"
    remesh_iterations: int = 10
    max_surface_distance: float = 0.5
    max_attempts: int = 8

    def __post_init__(self) -> None:
        # JSON gives lists and dicts back; store tuples of VariantConfig so configs compare equal.
        variants = tuple(
            v if isinstance(v, VariantConfig) else VariantConfig(**v) for v in self.variants
        )
        object.__setattr__(self, "variants", variants)
        # a manifest without a field added later predates it: the value that changes nothing
        if isinstance(self.partial, dict):
            partial = _BENCHMARK_ADDED_LATER["partial"] | self.partial
            object.__setattr__(self, "partial", PartialConfig(**partial))
        if isinstance(self.scan, dict):
            scan = _BENCHMARK_ADDED_LATER["scan"] | self.scan
            object.__setattr__(self, "scan", ScanConfig(**scan))

    @property
    def n_subjects(self) -> int:
        """Training, test and validation subjects."""
        return self.n_train_subjects + self.n_test_subjects + self.n_val_subjects

    @property
    def n_poses(self) -> int:
        """Training, test and validation poses."""
        return self.n_train_poses + self.n_test_poses + self.n_val_poses

    def validate(self) -> None:
        """Raise ``ConfigError`` (before any heavy work) when the config cannot work."""
        self._validate_sizes()
        self._validate_mesh_and_name()
        self._validate_ages()
        if self.remesh_iterations < 1 or self.max_attempts < 1 or self.max_surface_distance <= 0:
            raise ConfigError(
                "remesh_iterations and max_attempts must be >= 1, max_surface_distance > 0"
            )
        self._validate_test_sets()

    def _validate_sizes(self) -> None:
        """The split sizes: at least one subject and pose per split, at most 100 of each."""
        for key in ("n_train_subjects", "n_test_subjects", "n_train_poses", "n_test_poses"):
            if getattr(self, key) < 1:
                raise ConfigError(f"HumansConfig.{key}={getattr(self, key)} must be at least 1")
        if (
            self.n_val_subjects < 0
            or self.n_val_poses < 0
            or ((self.n_val_subjects == 0) != (self.n_val_poses == 0))
        ):
            raise ConfigError(
                f"n_val_subjects={self.n_val_subjects} and n_val_poses={self.n_val_poses}: both "
                "must be at least 1 (a validation split), or both 0 (none)"
            )
        if self.n_subjects > 100 or self.n_poses > 100:
            raise ConfigError(
                "at most 100 subjects and 100 poses (shape names use two digits); got "
                f"{self.n_subjects} subjects and {self.n_poses} poses"
            )

    def _validate_mesh_and_name(self) -> None:
        """The remeshing target, the template topology and the folder name."""
        if self.target_vertices < 200:
            raise ConfigError(
                f"target_vertices={self.target_vertices} is too low (use at least 200)"
            )
        if self.topology not in KNOWN_TOPOLOGIES:
            raise ConfigError(
                f"topology {self.topology!r} is not supported; use one of {KNOWN_TOPOLOGIES} "
                "(legacy_default fails to build in anny 0.6.2)"
            )
        if not self.name or "/" in self.name:
            raise ConfigError(f"dataset name {self.name!r} must be a plain folder name")
        if self.poses not in POSE_SETS:
            raise ConfigError(f"poses={self.poses!r}: use one of {', '.join(POSE_SETS)}")

    def _validate_ages(self) -> None:
        """The adults' ages, the number of children and their ages."""
        if not 0 <= self.min_age < self.max_age <= 90:
            raise ConfigError(
                f"ages must satisfy 0 <= min_age < max_age <= 90, got {self.min_age}, "
                f"{self.max_age}"
            )
        if self.children < 0 or self.children > min(
            self.n_test_subjects, self.n_val_subjects or self.n_test_subjects
        ):
            raise ConfigError(
                f"children={self.children}: must be between 0 and the number of test subjects "
                f"({self.n_test_subjects}) and of validation subjects ({self.n_val_subjects})"
            )
        if not 0 <= self.train_children < self.n_train_subjects:
            raise ConfigError(
                f"train_children={self.train_children}: must be between 0 and one less than the "
                f"number of training subjects ({self.n_train_subjects}): training keeps an adult"
            )
        if not 0 <= self.child_min_age < self.child_max_age <= 18:
            raise ConfigError(
                "child ages must satisfy 0 <= child_min_age < child_max_age <= 18, got "
                f"{self.child_min_age}, {self.child_max_age}"
            )

    def _validate_test_sets(self) -> None:
        """The variants (unique suffixes, each valid) and the benchmarks (each valid, no
        variant in their folders)."""
        suffixes = [v.suffix for v in self.variants]
        if len(set(suffixes)) != len(suffixes):
            raise ConfigError(f"variant suffixes must be unique, got {suffixes}")
        for variant in self.variants:
            variant.validate()
        if self.partial is not None:
            self.partial.validate(self.n_test_poses, self.n_train_poses, self.n_val_poses)
            check_no_clash(suffixes, {NULL_SUFFIX, *(f"_{k}" for k in PARTIAL_KINDS)}, "partial")
        if self.scan is not None:
            self.scan.validate(self.n_test_poses, self.n_val_poses)
            check_no_clash(suffixes, SCAN_SUFFIXES.values(), "scan")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (the key a manifest is compared with)."""
        out = dataclasses.asdict(self)
        out["variants"] = [dataclasses.asdict(v) for v in self.variants]
        out["partial"] = None if self.partial is None else dataclasses.asdict(self.partial)
        out["scan"] = None if self.scan is None else dataclasses.asdict(self.scan)
        for benchmark, added in _BENCHMARK_ADDED_LATER.items():
            for key, value in added.items():
                if out[benchmark] is not None and out[benchmark][key] == value:
                    del out[benchmark][key]
        for key, value in _ADDED_LATER.items():  # folders made before them stay complete
            if out[key] == value:
                del out[key]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HumansConfig:
        """Inverse of ``to_dict``; unknown keys raise ``ConfigError``."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ConfigError(
                f"unknown HumansConfig keys {sorted(unknown)}; known: {sorted(names)}"
            )
        return cls(**data)

    def is_child(self, subject: int) -> bool:
        """Whether subject ``subject`` (index over training, test, validation) is a child."""
        if subject < self.n_train_subjects:
            return subject >= self.n_train_subjects - self.train_children
        if self.children == 0:
            return False
        test_end = self.n_train_subjects + self.n_test_subjects
        in_test = test_end - self.children <= subject < test_end
        in_val = self.n_val_subjects > 0 and self.n_subjects - self.children <= subject
        return in_test or in_val

    def age_range(self, subject: int) -> tuple[float, float]:
        """``(youngest, oldest)`` morphological age subject ``subject`` is drawn from."""
        if self.is_child(subject):
            return self.child_min_age, self.child_max_age
        return self.min_age, self.max_age

    def variant_name(self, variant: VariantConfig) -> str:
        """Folder name of a variant dataset, e.g. ``HUMANS_cloud``."""
        return f"{self.name}{variant.suffix}"

    def without_partial(self) -> HumansConfig:
        """The config of the dataset and its variants alone (what their manifests record):
        without the benchmarks of the test split (``partial`` and ``scan``)."""
        return dataclasses.replace(self, partial=None, scan=None)

    def partial_key(self) -> HumansConfig:
        """What the partial benchmark's manifests record: without ``scan``."""
        return dataclasses.replace(self, scan=None)

    def scan_key(self) -> HumansConfig:
        """What the scan benchmark's manifests record: without ``partial``."""
        return dataclasses.replace(self, partial=None)

    def partial_names(self) -> dict[str, str]:
        """Folders of the partial benchmark: ``{"null": "HUMANS_null", "cuts": "HUMANS_cuts",
        "holes": "HUMANS_holes"}`` (empty without ``partial``)."""
        if self.partial is None:
            return {}
        return {"null": f"{self.name}{NULL_SUFFIX}"} | {
            k: f"{self.name}_{k}" for k in PARTIAL_KINDS
        }

    def scan_names(self) -> dict[str, str]:
        """Folders of the scan benchmark: ``{"scan": "HUMANS_scan", "ref": "HUMANS_scan_ref",
        "null": "HUMANS_scan_null"}`` (empty without ``scan``)."""
        if self.scan is None:
            return {}
        return {k: f"{self.name}{suffix}" for k, suffix in SCAN_SUFFIXES.items()}


def small_config(**overrides: Any) -> HumansConfig:
    """A tiny, low-resolution config for tests and smoke runs: 2+1+1 subjects x 2+1+1 poses, so
    4 training, 1 test and 1 validation shape of ~1,000 vertices, and three variants of the test
    and validation shapes.

    Args:
        **overrides: fields to change.
    """
    base = dict(
        n_train_subjects=2,
        n_test_subjects=1,
        n_train_poses=2,
        n_test_poses=1,
        n_val_subjects=1,
        n_val_poses=1,
        target_vertices=1000,
        variants=(
            VariantConfig("_iso2k", "iso", 2000),
            VariantConfig("_dense", "dense", n_regions=2, refine_levels=1),
            VariantConfig("_cloud", "cloud"),
        ),
        name="HUMANS_small",
        remesh_iterations=5,
    )
    base.update(overrides)
    return HumansConfig(**base)
