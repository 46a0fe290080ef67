"""The left-right mirrored ground truth of generated humans (``corres_sym/*.sym.vts``).

anny's template is mirror-symmetric across its sagittal plane (``x = 0``): reflecting its rest
vertices maps the vertex set onto itself (to 1e-9), so each template vertex ``r`` has a mirror
vertex ``mirror[r]``. Row ``r`` of a generated ``.vts`` is template vertex ``r`` (the shape's
vertex nearest to it), so the mirrored ground truth of a shape is row ``mirror[r]`` of its own
``.vts``: the vertex at the mirror image of template vertex ``r``. This is the file that FAUST_r
and SCAPE_r ship; with it, evaluation counts the symmetric flips and the part-flipped pairs
(``n_sym_flips``, ``n_pairs_part_flipped``) on synthetic sets too, so that a model can be
chosen against flips on synthetic validation shapes alone.

``python -m rfmnet.data.humans.mirror FOLDER...`` writes ``FOLDER/corres_sym/`` for generated
folders (those with the generator's manifest); other folders are refused untouched.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from rfmnet.atomic import atomic_write_text
from rfmnet.data.humans.manifest import is_owned, read_manifest
from rfmnet.data.vts import read_vts
from rfmnet.errors import ConfigError, CorrespondenceError, ShapeError
from rfmnet.geometry.io import read_shape

log = logging.getLogger(__name__)

#: a template vertex's reflection must land this close to another vertex (share of the extent)
MIRROR_TOLERANCE = 1e-6


def template_mirror(verts: np.ndarray, axis: int = 0) -> np.ndarray:
    """``mirror [T]``: the vertex at the reflection of each template vertex across the plane
    ``verts[:, axis] = 0``.

    Raises:
        CorrespondenceError: the template is not mirror-symmetric (a reflection lands farther
            than :data:`MIRROR_TOLERANCE` of the extent from every vertex, or the map is not an
            involution).
    """
    verts = np.asarray(verts, np.float64)
    reflected = verts.copy()
    reflected[:, axis] *= -1.0
    dist, mirror = cKDTree(verts).query(reflected)
    extent = float(np.ptp(verts, axis=0).max()) or 1.0
    if (
        dist.max() > MIRROR_TOLERANCE * extent
        or not (mirror[mirror] == np.arange(len(verts))).all()
    ):
        raise CorrespondenceError(
            f"the template is not mirror-symmetric across axis {axis}: a reflected vertex lies "
            f"{dist.max() / extent:.2e} of the extent from the nearest vertex (tolerance "
            f"{MIRROR_TOLERANCE:g}); no mirrored ground truth can be derived"
        )
    return mirror.astype(np.int64)


def mirrored_rows(rows: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    """The mirrored ground truth of a shape: ``rows[mirror[r]]`` for each template row ``r``
    (0-based shape vertices)."""
    rows = np.asarray(rows, np.int64)
    if len(rows) != len(mirror):
        raise CorrespondenceError(
            f"{len(rows)} ground-truth rows, but the template has {len(mirror)} vertices: the "
            "rows of this .vts are not the template's"
        )
    return rows[mirror]


def generated_manifest(folder: Path) -> dict:
    """The manifest of a finished generation in ``folder``.

    Raises:
        ConfigError: ``folder`` was not written by the humans generator (its rows need not be
            anny's template vertices), or its generation is unfinished.
    """
    folder = Path(folder)
    if not is_owned(folder):
        raise ConfigError(
            f"{folder} was not written by the humans generator (no manifest of "
            "rfmnet.data.humans): its rows need not be anny's template vertices; nothing was "
            "written"
        )
    manifest = read_manifest(folder)
    if manifest.get("complete") is False:
        raise ConfigError(f"{folder} is an unfinished generation; generate it first")
    return manifest


def write_mirrored_truth(folder: Path, mirror: np.ndarray) -> int:
    """Write ``folder/corres_sym/NAME.sym.vts`` for every ``folder/corres/NAME.vts`` of a
    generated folder; return how many. Every file is checked before the first is written.

    Raises:
        ConfigError: ``folder`` was not written by the humans generator (nothing is written).
        CorrespondenceError: a ``.vts`` whose rows are not the template's vertices.
    """
    folder = Path(folder)
    generated_manifest(folder)
    vts = sorted((folder / "corres").glob("*.vts"))
    if not vts:
        raise ConfigError(f"{folder}/corres holds no .vts file: no ground truth to mirror")
    out = {}
    for path in vts:
        n_verts = len(read_shape(folder / "off" / f"{path.stem}.off")[0])
        try:
            out[path.stem] = mirrored_rows(read_vts(path, n_verts), mirror)
        except CorrespondenceError as err:
            raise CorrespondenceError(f"{path}: {err}") from err
    sym = folder / "corres_sym"
    sym.mkdir(exist_ok=True)
    for name, rows in out.items():
        text = "\n".join(str(int(i) + 1) for i in rows) + "\n"
        atomic_write_text(sym / f"{name}.sym.vts", text)
    return len(out)


def main(argv: list[str] | None = None) -> int:
    """``python -m rfmnet.data.humans.mirror FOLDER...``."""
    p = argparse.ArgumentParser(
        prog="python -m rfmnet.data.humans.mirror",
        description="Write the left-right mirrored ground truth (corres_sym/*.sym.vts) of "
        "generated human datasets, from anny's mirror-symmetric template.",
    )
    p.add_argument("folders", nargs="+", type=Path, help="generated dataset folders")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    from rfmnet.data.humans.model import load_body_model

    mirrors: dict[str, np.ndarray] = {}
    try:
        # every folder is checked before anny's model is loaded
        manifests = [generated_manifest(folder) for folder in args.folders]
        for folder, manifest in zip(args.folders, manifests, strict=True):
            topology = (manifest.get("template") or {}).get("topology", "notoes")
            if topology not in mirrors:
                model = load_body_model(topology)
                verts = model.model.template_vertices.detach().cpu().numpy()
                mirrors[topology] = template_mirror(verts)
            n = write_mirrored_truth(folder, mirrors[topology])
            log.info("%s: %d mirrored ground-truth files in corres_sym/", folder, n)
    except (ConfigError, CorrespondenceError, ShapeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
