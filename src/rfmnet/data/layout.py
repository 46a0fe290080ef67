"""Locating a dataset on disk, in the community layout or the authors' layout.

Community layout (``shape_data``)::

    <root>/<NAME>/off/*.off            shapes (.ply / .obj also accepted; one file per name)
    <root>/<NAME>/corres/*.vts         1-based template correspondences (optional)
    <root>/<NAME>/dist/*.mat           geodesic matrices, key ``dist`` (optional)
    <root>/<NAME>/corres_sym/*.sym.vts the left-right mirrored ground truth (optional: FAUST_r,
                                       SCAPE_r), for counting symmetric flips
    <root>/<NAME>/train.txt, test.txt  split lists, one shape name per line (optional)

Authors' layout: ``<root>/<NAME>/shapes/*.off`` with ``files_train.txt`` / ``files_test.txt``
(and ``corres/``, ``dist/`` beside them when present).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from rfmnet.errors import DatasetError, DatasetNotFoundError
from rfmnet.geometry.io import SUPPORTED_SUFFIXES

#: where the benchmark datasets are published, for the missing-dataset message
DATASET_SOURCES = {
    "FAUST_r": "remeshed FAUST (Ren et al. 2018, 'Continuous and orientation-preserving "
    "correspondences'), distributed with GeomFmaps (Donati et al. 2020) and ULRSSM "
    "(Cao et al. 2023)",
    "SCAPE_r": "remeshed SCAPE (Ren et al. 2018), distributed with GeomFmaps and ULRSSM",
    "SMAL_r": "remeshed SMAL (Donati et al. 2022, 'Deep orientation-aware functional maps')",
    "TOSCA_r": "remeshed TOSCA (Bronstein et al. 2008; remeshed version with the WTFMNet / "
    "Deep Shells data)",
    "SHREC16_cuts": "SHREC'16 Partial Correspondence (Cosmo et al. 2016), 'cuts' subset",
    "SHREC16_holes": "SHREC'16 Partial Correspondence (Cosmo et al. 2016), 'holes' subset",
    "HUMANS": "generated locally from the anny body model: run `make data` "
    "(or `python -m rfmnet.data.humans`)",
}


def default_data_root() -> Path:
    """``$RFMNET_DATA`` or ``./data``."""
    return Path(os.environ.get("RFMNET_DATA", "data"))


@dataclass
class DatasetFiles:
    """The files of one dataset.

    Attributes:
        name: dataset name (folder name).
        folder: ``<root>/<name>``.
        shapes: shape name -> file, sorted by name.
        corres_dir: folder of ``.vts`` files, or ``None``.
        dist_dir: folder of ``.mat`` geodesic matrices, or ``None``.
        sym_dir: folder of the mirrored ground truth ``<shape>.sym.vts``, or ``None``.
        split_files: ``{"train": path, "test": path}`` for the lists that exist.
        layout: ``community`` or ``authors``.
    """

    name: str
    folder: Path
    shapes: dict[str, Path]
    corres_dir: Path | None = None
    dist_dir: Path | None = None
    sym_dir: Path | None = None
    split_files: dict[str, Path] = field(default_factory=dict)
    layout: str = "community"

    def vts_path(self, shape: str) -> Path | None:
        if self.corres_dir is None:
            return None
        p = self.corres_dir / f"{shape}.vts"
        return p if p.exists() else None

    def sym_path(self, shape: str) -> Path | None:
        """The left-right mirrored ground truth ``corres_sym/<shape>.sym.vts``, if present."""
        if self.sym_dir is None:
            return None
        p = self.sym_dir / f"{shape}.sym.vts"
        return p if p.is_file() else None

    def dist_path(self, shape: str) -> Path | None:
        if self.dist_dir is None:
            return None
        p = self.dist_dir / f"{shape}.mat"
        return p if p.exists() else None


def locate_dataset(
    root: str | os.PathLike, name: str, shapes_subdir: str | None = None
) -> DatasetFiles:
    """Find a dataset's files.

    Args:
        root: data root (the folder that holds ``<name>/``).
        name: dataset folder name.
        shapes_subdir: force the shapes folder (relative to ``<root>/<name>``), e.g. ``null/off``.

    Raises:
        DatasetNotFoundError: with the folder expected, the files looked for and, for known
            datasets, where they are published.
        DatasetError: two files of one shape name in the shapes folder (``a.off``, ``a.ply``).
    """
    folder = Path(root).expanduser() / name
    candidates = [shapes_subdir] if shapes_subdir else ["off", "shapes"]
    for sub in candidates:
        d = folder / sub
        shapes = _shape_files(d)
        if shapes:
            layout = "authors" if sub == "shapes" else "community"
            split_names = (
                {"train": "files_train.txt", "test": "files_test.txt", "val": "files_val.txt"}
                if layout == "authors"
                else {"train": "train.txt", "test": "test.txt", "val": "val.txt"}
            )
            splits = {k: folder / v for k, v in split_names.items() if (folder / v).exists()}
            corres = folder / "corres"
            dist = folder / "dist"
            sym = folder / "corres_sym"
            return DatasetFiles(
                name=name,
                folder=folder,
                shapes=shapes,
                corres_dir=corres if corres.is_dir() else None,
                dist_dir=dist if dist.is_dir() else None,
                sym_dir=sym if sym.is_dir() else None,
                split_files=splits,
                layout=layout,
            )
    raise DatasetNotFoundError(_missing_message(folder, name, candidates))


def _shape_files(d: Path) -> dict[str, Path]:
    """Shape name -> file of a shapes folder.

    Raises:
        DatasetError: two files of one shape name (``a.off`` and ``a.ply``): which one is meant
            is not guessed.
    """
    if not d.is_dir():
        return {}
    files = sorted(p for p in d.iterdir() if p.suffix.lower() in SUPPORTED_SUFFIXES)
    by_name: dict[str, list[Path]] = {}
    for p in files:
        by_name.setdefault(p.stem, []).append(p)
    clashes = {n: ps for n, ps in by_name.items() if len(ps) > 1}
    if clashes:
        listed = "; ".join(" and ".join(str(p) for p in ps) for ps in list(clashes.values())[:3])
        if len(clashes) > 3:
            listed += f"; and {len(clashes) - 3} more"
        raise DatasetError(
            f"{d}: {len(clashes)} shape name(s) with several files ({listed}); each shape must "
            "have one file: remove or rename the extra ones"
        )
    return {n: ps[0] for n, ps in by_name.items()}


def _missing_message(folder: Path, name: str, subdirs: list[str]) -> str:
    looked = ", ".join(f"{folder / s}/*{{{','.join(SUPPORTED_SUFFIXES)}}}" for s in subdirs)
    where = DATASET_SOURCES.get(name)
    msg = (
        f"dataset {name!r} not found: expected the folder {folder} holding shapes in "
        f"off/ (community layout) or shapes/ (authors' layout); looked for {looked}. "
        "Set data.root=PATH (or the RFMNET_DATA environment variable) to the folder that "
        f"contains {name}/."
    )
    if where:
        msg += f" {name} is {where}."
    return msg
