"""What to generate: the dataset size, resolution, variants and seed, as plain dataclasses.

A config is plain data (ints, floats, strings, tuples), so it round-trips through JSON: the
manifest of a generated folder records it, and a folder is reused only if its recorded config
equals the requested one (``HumansConfig.to_dict`` is the comparison key).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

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


#: Kinds of partial shapes, each written to the folder ``<name>_<kind>``; their full ("null")
#: shapes go to ``<name>_null``.
PARTIAL_KINDS = ("cuts", "holes")
NULL_SUFFIX = "_null"


@dataclass(frozen=True)
class PartialConfig:
    """The partial benchmark of the test split, in the SHREC'16 layout (cuts and holes).

    Every test subject gets one full shape, its *null shape*, in one test pose (written to
    ``<name>_null`` as ``sSS``: the subject's id, so that it is a ``_``-separated token of the
    partial shapes' names); every other test pose of that subject gives ``copies`` partial shapes
    of each kind, ``sSS_pPP_cK`` (in ``<name>_cuts`` and ``<name>_holes``), each remeshed from
    its part of the posed template, with the ground truth of every partial vertex on the null
    shape (:mod:`rfmnet.data.humans.partial`).

    - ``cuts``: 1 to ``max_planes`` random planes, each keeping one side (the largest connected
      part after each); the part kept covers ``min_fraction`` to ``max_fraction`` of the area.
    - ``holes``: ``min_holes`` to ``max_holes`` geodesic discs removed, each covering
      ``min_hole_area`` to ``max_hole_area`` of the area, apart from each other; what is left
      is one connected piece (a draw that detaches a part, e.g. a hole around a wrist, is drawn
      again).

    Attributes:
        null_pose: which test pose (0: the first) the null shapes wear.
        copies: partial shapes per kind, subject and other test pose (each another draw).
        min_fraction: cuts: smallest area fraction kept.
        max_fraction: cuts: largest area fraction kept.
        max_planes: cuts: most planes per shape.
        min_holes: holes: fewest discs per shape.
        max_holes: holes: most discs per shape.
        min_hole_area: holes: smallest area fraction of a disc.
        max_hole_area: holes: largest area fraction of a disc.
        max_draws: random draws per partial shape before giving up (a draw is cheap: the
            remeshing follows only an accepted one).
    """

    null_pose: int = 0
    copies: int = 2
    min_fraction: float = 0.4
    max_fraction: float = 0.9
    max_planes: int = 2
    min_holes: int = 3
    max_holes: int = 6
    min_hole_area: float = 0.01
    max_hole_area: float = 0.04
    max_draws: int = 100

    def validate(self, n_test_poses: int) -> None:
        """Raise ``ConfigError`` when the settings cannot work (``n_test_poses``: the config's)."""
        if n_test_poses < 2 or not 0 <= self.null_pose < n_test_poses:
            raise ConfigError(
                f"partial: null_pose={self.null_pose} must be one of the {n_test_poses} test "
                "poses, and the partial shapes need at least one other (n_test_poses >= 2)"
            )
        if self.copies < 1 or self.max_planes < 1 or self.max_draws < 1:
            raise ConfigError("partial: copies, max_planes and max_draws must be at least 1")
        if not 0 < self.min_fraction < self.max_fraction < 1:
            raise ConfigError(
                f"partial: need 0 < min_fraction < max_fraction < 1, got {self.min_fraction}, "
                f"{self.max_fraction}"
            )
        if not 1 <= self.min_holes <= self.max_holes:
            raise ConfigError(
                f"partial: need 1 <= min_holes <= max_holes, got {self.min_holes}, {self.max_holes}"
            )
        if not 0 < self.min_hole_area <= self.max_hole_area or (
            self.max_holes * self.max_hole_area > 0.5
        ):
            raise ConfigError(
                "partial: need 0 < min_hole_area <= max_hole_area and at most half of the area "
                f"in holes (max_holes * max_hole_area <= 0.5), got {self.min_hole_area}, "
                f"{self.max_hole_area} with max_holes={self.max_holes}"
            )


#: Folders of the scan-like benchmark, ``<name><suffix>``: the scans, the clean meshes on the same
#: pairs (the reference) and the full shapes both map to.
SCAN_SUFFIXES = {"scan": "_scan", "ref": "_scan_ref", "null": "_scan_null"}


@dataclass(frozen=True)
class ScanConfig:
    """The scan-like benchmark of the test split: what a 3D scanner gives of each test shape.

    Every test subject gets a full shape in one test pose (``<name>_scan_null/off/sSS.off``: the
    same mesh as the partial benchmark's null shape, ``<name>_null/off/sSS.off``); every other
    test pose of that subject gives ``copies`` scans ``sSS_pPP_cK`` (``<name>_scan``), each a
    point cloud (an OFF file with no faces) made from the posed template in three steps, each
    with its own seed stream (so that switching one off leaves the other two as they were):

    1. missing patches: ``min_holes`` to ``max_holes`` geodesic discs removed, each of
       ``min_hole_area`` to ``max_hole_area`` of the area (the partial benchmark's holes:
       :func:`rfmnet.data.humans.partial.draw_holes`; apart, one connected piece left). The
       defaults, 2-4 discs of 2.5-3.5 %, remove 5-14 % of the area: the patches a scanner
       misses (occluded or dark regions), not a partial shape. ``max_holes=0``: none.
    2. sampling: ``points`` times the kept area fraction points, uniform with respect to area
       on the kept surface (so the density of ``points`` on the whole body; default the
       dataset's ``target_vertices``, ~5,000), not at the mesh's vertices.
    3. noise: every point moved by an isotropic Gaussian of standard deviation ``noise`` times
       the diagonal of the posed body's bounding box (default 0.005: ~1 cm on a 1.7 m body,
       about half the 5k meshes' edge length; the depth noise of a consumer depth camera at
       1-2 m). ``0``: none.

    The ground truth of a point is exact: its sample point's template face and barycentric
    coordinates name a body point, whose position on the null pose gives its nearest null-shape
    vertex (before the noise: the noise moves the measurement, not the body point).

    The reference (``<name>_scan_ref``) holds, under the same names, the clean full mesh of each
    scan's pose (the dataset's ``<name>/off/sSS_pPP.off``, byte for byte) with the ground truth
    of every vertex on the same null shape: the same pairs, scored on a mesh.

    Attributes:
        null_pose: which test pose (0: the first) the full shapes wear.
        copies: scans per subject and other test pose (each another draw).
        points: points on the whole body (``None``: ``target_vertices``).
        noise: Gaussian noise, standard deviation as a fraction of the bounding-box diagonal.
        min_holes: fewest missing patches per scan.
        max_holes: most missing patches per scan (0: none).
        min_hole_area: smallest area fraction of a patch.
        max_hole_area: largest area fraction of a patch.
        max_draws: random draws of the patches per scan before giving up.
    """

    null_pose: int = 0
    copies: int = 2
    points: int | None = None
    noise: float = 0.005
    min_holes: int = 2
    max_holes: int = 4
    min_hole_area: float = 0.025
    max_hole_area: float = 0.035
    max_draws: int = 100

    def validate(self, n_test_poses: int) -> None:
        """Raise ``ConfigError`` when the settings cannot work (``n_test_poses``: the config's)."""
        if n_test_poses < 2 or not 0 <= self.null_pose < n_test_poses:
            raise ConfigError(
                f"scan: null_pose={self.null_pose} must be one of the {n_test_poses} test poses, "
                "and the scans need at least one other (n_test_poses >= 2)"
            )
        if self.copies < 1 or self.max_draws < 1:
            raise ConfigError(
                f"scan: copies={self.copies} and max_draws={self.max_draws} must be at least 1"
            )
        if self.points is not None and self.points < 200:
            raise ConfigError(f"scan: points={self.points} is too low (use at least 200)")
        if not 0 <= self.noise <= 0.05:
            raise ConfigError(
                f"scan: noise={self.noise} must be in [0, 0.05] (a fraction of the bounding-box "
                "diagonal: 0.005 is ~1 cm on a body)"
            )
        if not 0 <= self.min_holes <= self.max_holes:
            raise ConfigError(
                f"scan: need 0 <= min_holes <= max_holes, got {self.min_holes}, {self.max_holes}"
            )
        if self.max_holes > 0 and (
            not 0 < self.min_hole_area <= self.max_hole_area
            or self.max_holes * self.max_hole_area > 0.5
        ):
            raise ConfigError(
                "scan: need 0 < min_hole_area <= max_hole_area and at most half of the area "
                f"in patches (max_holes * max_hole_area <= 0.5), got {self.min_hole_area}, "
                f"{self.max_hole_area} with max_holes={self.max_holes}"
            )


#: fields added after generator version 2's folders, with the value that changes nothing: left out
#: of the manifest's config at that value, so the folders written before them stay complete
_ADDED_LATER = {
    "children": 0,
    "child_min_age": 4.0,
    "child_max_age": 11.0,
    "partial": None,
    "scan": None,
}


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
        child_min_age: youngest child (years).
        child_max_age: oldest child (years).
        partial: the partial benchmark of the test split (``<name>_null``, ``<name>_cuts``,
            ``<name>_holes``; see :class:`PartialConfig`), or ``None`` (default: none). The
            dataset and its variants do not depend on it: its own manifests record it.
        scan: the scan-like benchmark of the test split (``<name>_scan``, ``<name>_scan_ref``,
            ``<name>_scan_null``; see :class:`ScanConfig`), or ``None`` (default: none);
            independent of the dataset and of ``partial`` as ``partial`` is.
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
    child_min_age: float = 4.0
    child_max_age: float = 11.0
    partial: PartialConfig | None = None
    scan: ScanConfig | None = None
    remesh_iterations: int = 10
    max_surface_distance: float = 0.5
    max_attempts: int = 8

    def __post_init__(self) -> None:
        # JSON gives lists and dicts back; store tuples of VariantConfig so configs compare equal.
        variants = tuple(
            v if isinstance(v, VariantConfig) else VariantConfig(**v) for v in self.variants
        )
        object.__setattr__(self, "variants", variants)
        if isinstance(self.partial, dict):
            object.__setattr__(self, "partial", PartialConfig(**self.partial))
        if isinstance(self.scan, dict):
            object.__setattr__(self, "scan", ScanConfig(**self.scan))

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
        if not 0 <= self.child_min_age < self.child_max_age <= 18:
            raise ConfigError(
                "child ages must satisfy 0 <= child_min_age < child_max_age <= 18, got "
                f"{self.child_min_age}, {self.child_max_age}"
            )
        if self.remesh_iterations < 1 or self.max_attempts < 1 or self.max_surface_distance <= 0:
            raise ConfigError(
                "remesh_iterations and max_attempts must be >= 1, max_surface_distance > 0"
            )
        suffixes = [v.suffix for v in self.variants]
        if len(set(suffixes)) != len(suffixes):
            raise ConfigError(f"variant suffixes must be unique, got {suffixes}")
        for variant in self.variants:
            variant.validate()
        if self.partial is not None:
            self.partial.validate(self.n_test_poses)
            clash = set(suffixes) & {NULL_SUFFIX, *(f"_{k}" for k in PARTIAL_KINDS)}
            if clash:
                raise ConfigError(
                    f"variant suffixes {sorted(clash)} are the partial benchmark's folders; "
                    "rename the variants"
                )
        if self.scan is not None:
            self.scan.validate(self.n_test_poses)
            clash = set(suffixes) & set(SCAN_SUFFIXES.values())
            if clash:
                raise ConfigError(
                    f"variant suffixes {sorted(clash)} are the scan benchmark's folders; "
                    "rename the variants"
                )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (the key a manifest is compared with)."""
        out = dataclasses.asdict(self)
        out["variants"] = [dataclasses.asdict(v) for v in self.variants]
        out["partial"] = None if self.partial is None else dataclasses.asdict(self.partial)
        out["scan"] = None if self.scan is None else dataclasses.asdict(self.scan)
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
