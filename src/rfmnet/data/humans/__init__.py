"""The embedded default dataset: FAUST-like human bodies generated offline with anny.

N subjects x M poses of anny's body model on one template topology (``notoes``: 12,272
vertices, watertight, one component), each shape remeshed independently, written in the
community layout so the ordinary reader loads it::

    <root>/HUMANS/off/s03_p07.off      remeshed, normalized (area-weighted centroid, unit area)
    <root>/HUMANS/corres/s03_p07.vts   row r: 1-based index of the vertex nearest to template
                                       vertex r (all 12,272 rows, same rows in every file)
    <root>/HUMANS/train.txt, test.txt, val.txt
                                       training subjects x training poses / test x test /
                                       validation x validation: no subject or pose shared
    <root>/HUMANS/manifest.json        config, versions, files and hashes (written last)
    <root>/HUMANS_iso2k/, _iso8k/, _dense/, _qes/, _mc/, _cloud/
                                       the test and validation splits re-discretized (Table 2)
    <root>/HUMANS_null/, _cuts/, _holes/
                                       with ``partial``: the test split's partial benchmark in
                                       the SHREC'16 layout (``rfmnet.data.humans.partialset``)
    <root>/HUMANS_scan/, _scan_ref/, _scan_null/
                                       with ``scan``: the test split as scanner-like point
                                       clouds (missing patches, noise), the clean meshes on the
                                       same pairs, and their full shapes
                                       (``rfmnet.data.humans.scanset``)

Needs the ``synth`` extra (anny, pymeshlab). From Python::

    from rfmnet.data.humans import HumansConfig, ensure_humans
    folder = ensure_humans(Path("data"), HumansConfig())

From the shell: ``python -m rfmnet.data.humans --help`` (``make data``). The first run builds
anny's model (~3 min, ~1.8 GB RAM, ~760 MB in ``$ANNY_CACHE_DIR``, default
``~/.cache/rfmnet/anny``); later runs reuse it, and a complete folder is never regenerated.
"""

from rfmnet.data.humans.config import (
    DEFAULT_VARIANTS,
    GENERATOR_VERSION,
    HumansConfig,
    PartialConfig,
    ScanConfig,
    VariantConfig,
    small_config,
)
from rfmnet.data.humans.generate import ensure_humans, generate_humans
from rfmnet.data.humans.manifest import is_complete, read_manifest
from rfmnet.data.humans.poser import shape_name, split_names, val_names

__all__ = [
    "DEFAULT_VARIANTS",
    "GENERATOR_VERSION",
    "HumansConfig",
    "PartialConfig",
    "ScanConfig",
    "VariantConfig",
    "ensure_humans",
    "generate_humans",
    "is_complete",
    "read_manifest",
    "shape_name",
    "small_config",
    "split_names",
    "val_names",
]
