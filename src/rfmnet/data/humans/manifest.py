"""The manifest of a generated folder and what it decides: which folders the generator owns,
when a folder is complete (its manifest matches the requested config and its files exist), and
the split lists and manifests written at the end of a generation (see
:mod:`rfmnet.data.humans.generate`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import json
import re
from pathlib import Path
from typing import TYPE_CHECKING

from rfmnet.atomic import atomic_write_text
from rfmnet.data.humans import poses as P
from rfmnet.data.humans.config import GENERATOR_VERSION, HumansConfig, VariantConfig
from rfmnet.errors import ConfigError

if TYPE_CHECKING:
    from rfmnet.data.humans.poser import Poser
    from rfmnet.data.humans.shapejob import ShapeResult

MANIFEST = "manifest.json"
#: shape files the generator writes: ``s03_p07`` (full), ``s03`` (null), ``s03_p07_c1`` (partial)
_SHAPE_FILE = re.compile(r"^s\d\d(_p\d\d(_c\d+)?)?\.(off|vts)$")


def split_of(config: HumansConfig, subject: int) -> str:
    """The split of a subject (and of every shape it wears a pose in)."""
    if subject < config.n_train_subjects:
        return "train"
    return "test" if subject < config.n_train_subjects + config.n_test_subjects else "val"


def sha256_file(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def package_versions() -> dict[str, str]:
    out = {}
    for pkg in ("rfmnet", "anny", "pymeshlab", "numpy", "scipy", "torch", "trimesh"):
        try:
            out[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            out[pkg] = "unknown"
    return out


def dataset_names(config: HumansConfig) -> list[str]:
    """The dataset and its variants (the folders of one generation of the full shapes)."""
    return [config.name] + [config.variant_name(v) for v in config.variants]


def owned_names(config: HumansConfig) -> list[str]:
    """Every folder ``config`` writes: the dataset, its variants, the partial and the scan
    benchmarks'."""
    return (
        dataset_names(config)
        + list(config.partial_names().values())
        + list(config.scan_names().values())
    )


def read_manifest(folder: Path) -> dict | None:
    """The manifest of a generated folder, or ``None`` when absent or unreadable."""
    path = Path(folder) / MANIFEST
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def is_complete(folder: Path, config: HumansConfig, verify_hashes: bool = False) -> bool:
    """Whether ``folder`` (``root/<config.name>``) holds a finished generation of ``config``.

    True when its manifest was written by this generator version for an equal config (without
    ``partial``: the full shapes do not depend on it) and every file it lists (in the folder and
    in the variant folders beside it) exists; with ``config.partial``, also the partial
    benchmark's folders beside it (:func:`partial_complete`), with ``config.scan`` the scan
    benchmark's (:func:`scan_complete`).

    Args:
        folder: the dataset folder.
        config: the requested config.
        verify_hashes: also re-hash every file (slower) instead of only checking existence.
    """
    folder = Path(folder)
    if not _manifest_complete(folder, config.without_partial(), verify_hashes):
        return False
    if config.partial is not None and not partial_complete(folder.parent, config, verify_hashes):
        return False
    return config.scan is None or scan_complete(folder.parent, config, verify_hashes)


def partial_complete(root: Path, config: HumansConfig, verify_hashes: bool = False) -> bool:
    """Whether the partial benchmark's folders of ``config`` (``config.partial_names()``) under
    ``root`` are complete: each has a manifest of this generator version for ``config`` (without
    ``scan``: adding the scan benchmark leaves them complete) and the files it lists exist."""
    return all(
        _manifest_complete(Path(root) / name, config.partial_key(), verify_hashes)
        for name in config.partial_names().values()
    )


def scan_complete(root: Path, config: HumansConfig, verify_hashes: bool = False) -> bool:
    """Whether the scan benchmark's folders of ``config`` (``config.scan_names()``) under
    ``root`` are complete (their manifests record ``config`` without ``partial``)."""
    return all(
        _manifest_complete(Path(root) / name, config.scan_key(), verify_hashes)
        for name in config.scan_names().values()
    )


def _manifest_complete(folder: Path, config: HumansConfig, verify_hashes: bool) -> bool:
    """``folder``'s manifest records ``config`` (this generator version) and its files exist."""
    manifest = read_manifest(folder)
    if not is_owned(folder) or manifest is None:  # another program's manifest: not ours
        return False
    if manifest.get("generator_version") != GENERATOR_VERSION:
        return False
    if manifest.get("config") != config.to_dict():
        return False
    root = folder.parent
    files = manifest.get("files", {})
    if not files:
        return False
    for rel, digest in files.items():
        path = root / rel
        if not path.is_file():
            return False
        if verify_hashes and sha256_file(path) != digest:
            return False
    return True


def check_owned(root: Path, config: HumansConfig) -> None:
    """Refuse to write into a folder the generator did not create.

    Every folder of ``config`` (the dataset, its variants and the partial benchmark's folders
    under ``root``) must be absent, empty, or carry a manifest written by this generator
    (complete or a placeholder of an interrupted run). Checked before any file is written.

    Raises:
        ConfigError: a folder holds other files (e.g. a user's own dataset of that name).
    """
    for name in owned_names(config):
        folder = Path(root) / name
        if not folder.exists() or is_owned(folder):
            continue
        if folder.is_dir() and not any(folder.iterdir()):
            continue
        raise ConfigError(
            f"{folder} exists and was not written by the humans generator (no {MANIFEST} of "
            "rfmnet.data.humans in it); nothing was changed. To use your own data there, pass "
            f"data=generic data.root={Path(root)} data.name={config.name}; to generate the "
            "embedded bodies, choose another data.name or data.root"
        )


def is_owned(folder: Path) -> bool:
    manifest = read_manifest(folder)
    return isinstance(manifest, dict) and manifest.get("generator") == "rfmnet.data.humans"


def claim_folder(folder: Path) -> None:
    """Create ``folder`` and mark it as the generator's (a placeholder manifest, replaced by the
    real one at the end: an interrupted run is never mistaken for a complete one)."""
    folder.mkdir(parents=True, exist_ok=True)
    placeholder = {"generator": "rfmnet.data.humans", "complete": False}
    atomic_write_text(folder / MANIFEST, json.dumps(placeholder) + "\n")


def clear_generated(folder: Path) -> None:
    """Remove what an earlier generation wrote in ``folder`` (an owned folder: see
    ``check_owned``); other files are left alone."""
    for sub in ("off", "corres"):
        if (folder / sub).is_dir():
            for path in (folder / sub).iterdir():
                if _SHAPE_FILE.match(path.name):
                    path.unlink()
    for split in ("train.txt", "test.txt", "val.txt"):
        (folder / split).unlink(missing_ok=True)


def prepare_benchmark_folders(root: Path, names: dict[str, str]) -> None:
    """Claim and empty each folder of a test benchmark written beside a dataset (``names``:
    kind -> folder name), with its ``off/`` and, but for the ``null`` shapes, ``corres/``."""
    for kind, name in names.items():
        claim_folder(root / name)
        clear_generated(root / name)
        (root / name / "off").mkdir(exist_ok=True)
        if kind != "null":
            (root / name / "corres").mkdir(exist_ok=True)


def write_benchmark_manifests(
    root: Path,
    names: dict[str, str],
    results: list,
    *,
    parent: str,
    kind_key: str,
    settings: dict,
    config_key: dict,
    versions: dict,
    layout,
) -> None:
    """Each benchmark folder's split lists (``test.txt``; ``train.txt`` and ``val.txt`` for the
    shapes whose manifest entry says that ``split``) and manifest, written last.

    Args:
        root: data root.
        names: kind -> folder name (e.g. ``null``, ``cuts``, ``holes``).
        results: per subject, ``.shapes[kind]`` (manifest entries) and ``.files[kind]`` (path ->
            sha256) of what its worker wrote.
        parent: the dataset the benchmark was made from.
        kind_key: the manifest's key for the folder's kind (``partial`` / ``scan``).
        settings: the benchmark's settings (as a dict).
        config_key: what decides the folder's content (:meth:`HumansConfig.partial_key` /
            ``scan_key``), as a dict.
        versions: :func:`package_versions`.
        layout: ``layout(kind) -> str``, the folder's naming scheme in words.
    """
    for kind, folder_name in names.items():
        folder = Path(root) / folder_name
        shapes = [s for r in results for s in r.shapes.get(kind, [])]
        files = {k: v for r in results for k, v in r.files.get(kind, {}).items()}
        for split in dict.fromkeys(s.get("split", "test") for s in shapes):  # test first
            names_in = [s["name"] for s in shapes if s.get("split", "test") == split]
            atomic_write_text(folder / f"{split}.txt", "\n".join(names_in) + "\n")
            files[f"{folder_name}/{split}.txt"] = sha256_file(folder / f"{split}.txt")
        manifest = {
            "generator": "rfmnet.data.humans",
            "generator_version": GENERATOR_VERSION,
            "parent": parent,
            kind_key: kind,
            "settings": settings,
            "config": config_key,
            "versions": versions,
            "layout": layout(kind),
            "shapes": shapes,
            "files": dict(sorted(files.items())),
        }
        atomic_write_text(folder / MANIFEST, json.dumps(manifest, indent=1) + "\n")


def pose_split(config: HumansConfig, pose: int) -> str:
    if pose < config.n_train_poses:
        return "train"
    return "test" if pose < config.n_train_poses + config.n_test_poses else "val"


def write_splits_and_manifests(
    config: HumansConfig,
    root: Path,
    folders: dict[str, Path],
    poser: Poser,
    used: dict[str, tuple[int, P.Pose]],
    results: dict[str, ShapeResult],
    train: list[str],
    test: list[str],
    val: list[str],
) -> None:
    """Write the split lists of the dataset and its variants, then the variants' manifests and
    last the dataset's (its manifest marks the generation complete)."""
    base = folders[config.name]
    lists = {"train.txt": train, "test.txt": test, "val.txt": val}
    lists = {k: v for k, v in lists.items() if v}
    for split_file, names in lists.items():
        atomic_write_text(base / split_file, "\n".join(names) + "\n")
    files: dict[str, str] = {}
    for name in train + test + val:
        files.update(results[name].files)
    for split_file in lists:
        files[f"{config.name}/{split_file}"] = sha256_file(base / split_file)
    for variant in config.variants:
        _write_variant(config, variant, folders[config.variant_name(variant)], lists, files)
    shapes = _shape_entries(config, used, results, train + test + val)
    manifest = _dataset_manifest(config, poser, shapes, files)
    atomic_write_text(base / MANIFEST, json.dumps(manifest, indent=1) + "\n")


def _write_variant(
    config: HumansConfig,
    variant: VariantConfig,
    folder: Path,
    lists: dict[str, list[str]],
    files: dict[str, str],
) -> None:
    """Write a variant's ``test.txt`` / ``val.txt`` (those of ``lists``; their hashes are added
    to ``files``) and its manifest (the files of ``files`` in its folder)."""
    vname = config.variant_name(variant)
    for split_file in ("test.txt", "val.txt"):
        if split_file in lists:
            atomic_write_text(folder / split_file, "\n".join(lists[split_file]) + "\n")
            files[f"{vname}/{split_file}"] = sha256_file(folder / split_file)
    vfiles = {k: v for k, v in files.items() if k.startswith(f"{vname}/")}
    vmanifest = {
        "generator": "rfmnet.data.humans",
        "generator_version": GENERATOR_VERSION,
        "parent": config.name,
        "variant": dataclasses.asdict(variant),
        "config": config.to_dict(),
        "files": dict(sorted(vfiles.items())),
    }
    atomic_write_text(folder / MANIFEST, json.dumps(vmanifest, indent=1) + "\n")


def _shape_entries(
    config: HumansConfig,
    used: dict[str, tuple[int, P.Pose]],
    results: dict[str, ShapeResult],
    names: list[str],
) -> list[dict]:
    """The manifest entry of every shape ``sNN_pNN`` of ``names``: split, subject, pose and its
    family, attempt, vertex counts, joint angles."""
    shapes = []
    for name in names:
        attempt, pose = used[name]
        s, p = int(name[1:3]), int(name[5:7])
        shapes.append(
            {
                "name": name,
                "split": split_of(config, s),
                "subject": f"s{s:02d}",
                "pose": f"p{p:02d}",
                "family": pose.family,
                "attempt": attempt,
                "n_vertices": results[name].counts,
                "angles": pose.as_dict(),
            }
        )
    return shapes


def _dataset_manifest(
    config: HumansConfig, poser: Poser, shapes: list[dict], files: dict[str, str]
) -> dict:
    """The dataset's manifest: generator, config, package versions, template, subjects, poses,
    ``shapes`` and the hashes of all ``files``."""
    return {
        "generator": "rfmnet.data.humans",
        "generator_version": GENERATOR_VERSION,
        "config": config.to_dict(),
        "versions": package_versions(),
        "template": {
            "topology": config.topology,
            "n_vertices": poser.model.n_vertices,
            "n_faces": len(poser.model.faces),
        },
        "corres": "row r of every .vts is template vertex r (1-based index of the nearest "
        "vertex / point of the shape to that template vertex's posed position)",
        "datasets": dataset_names(config),
        "subjects": [{**s.as_dict(), "split": split_of(config, s.index)} for s in poser.subjects],
        "poses": [
            {
                "id": f"p{j:02d}",
                "split": pose_split(config, j),
                "family": pose.family,
                "angles": pose.as_dict(),
            }
            for j, pose in enumerate(poser.poses)
        ],
        "shapes": shapes,
        "files": dict(sorted(files.items())),
    }
