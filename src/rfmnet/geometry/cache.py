"""On-disk cache of preprocessed shapes (``SpectralShape``) as ``.npz`` files.

The key is a hash of the shape file's raw vertices and faces, the preprocessing options and a
format version, so a changed mesh or option never returns stale operators. Writes are atomic
(temp file + rename): concurrent writers of the same entry (two DDP ranks, two jobs) each write a
complete file and the last rename wins. A truncated, corrupt or mismatched file is logged as a
warning and recomputed by the caller, never a crash.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import zipfile
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from rfmnet.atomic import atomic_write_bytes
from rfmnet.geometry.shape import SpectralShape

log = logging.getLogger(__name__)

FORMAT_VERSION = 2  # 2: outward point-cloud normals, reoriented faces (new gradient operators)


def default_cache_dir() -> Path:
    """``$RFMNET_CACHE`` or ``~/.cache/rfmnet/operators``."""
    env = os.environ.get("RFMNET_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "rfmnet" / "operators"


def cache_key(verts: np.ndarray, faces: np.ndarray, options: dict) -> str:
    """Hex digest of raw geometry + options + format version."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(verts, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    h.update(json.dumps(options, sort_keys=True, default=str).encode())
    h.update(f"rfmnet-operators-v{FORMAT_VERSION}".encode())
    return h.hexdigest()[:32]


class OperatorCache:
    """A folder of ``<key>.npz`` entries.

    Args:
        root: cache folder (created on first write); ``None`` disables caching.
    """

    def __init__(self, root: str | os.PathLike | None):
        self.root = None if root is None else Path(root)

    def path(self, key: str) -> Path | None:
        return None if self.root is None else self.root / f"{key}.npz"

    def load(self, key: str) -> SpectralShape | None:
        """The cached shape, or ``None`` when absent or unreadable (with a warning)."""
        path = self.path(key)
        if path is None or not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                if str(z["key"]) != key or int(z["version"]) != FORMAT_VERSION:
                    raise ValueError("key or format version mismatch")
                return _unpack(z)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            log.warning("operator cache entry %s is unreadable (%s); recomputing it", path, exc)
            return None

    def save(self, key: str, shape: SpectralShape) -> None:
        """Write the entry atomically. The cache only saves time: a write that fails (a full
        disk, a read-only folder) is a warning, leaves no partial file, and the work goes on."""
        path = self.path(key)
        if path is None:
            return
        buf = io.BytesIO()
        np.savez(buf, key=np.array(key), version=np.array(FORMAT_VERSION), **_pack(shape))
        try:
            atomic_write_bytes(path, buf.getvalue())
        except OSError as exc:
            log.warning(
                "operator cache: could not write %s (%s); going on without caching this shape "
                "(free space there, or set RFMNET_CACHE to another folder)",
                path,
                exc.strerror or exc,
            )


def _pack(s: SpectralShape) -> dict[str, np.ndarray]:
    out = {
        "name": np.array(s.name),
        "verts": s.verts,
        "faces": s.faces,
        "mass": s.mass,
        "evals": s.evals,
        "evecs": s.evecs,
        "area": np.array(s.area),
        "vertex_map": s.vertex_map if s.vertex_map is not None else np.zeros(0, np.int64),
        "repairs": np.array(list(s.repairs), dtype=str),
    }
    for tag, mat in (("gradX", s.gradX), ("gradY", s.gradY)):
        if mat is not None:
            mat = sp.csr_matrix(mat)
            out[f"{tag}_data"] = mat.data.astype(np.float32)
            out[f"{tag}_indices"] = mat.indices
            out[f"{tag}_indptr"] = mat.indptr
    for name, value in s.features.items():
        out[f"feat_{name}"] = value
    return out


def _unpack(z) -> SpectralShape:
    n = len(z["verts"])
    grads = {}
    for tag in ("gradX", "gradY"):
        if f"{tag}_data" in z.files:
            grads[tag] = sp.csr_matrix(
                (z[f"{tag}_data"], z[f"{tag}_indices"], z[f"{tag}_indptr"]), shape=(n, n)
            )
        else:
            grads[tag] = None
    vmap = z["vertex_map"]
    shape = SpectralShape(
        name=str(z["name"]),
        verts=z["verts"],
        faces=z["faces"],
        mass=z["mass"],
        evals=z["evals"],
        evecs=z["evecs"],
        gradX=grads["gradX"],
        gradY=grads["gradY"],
        area=float(z["area"]),
        vertex_map=vmap if len(vmap) else None,
        features={f[5:]: z[f] for f in z.files if f.startswith("feat_")},
        repairs=[str(r) for r in z["repairs"]] if "repairs" in z.files else [],
    )
    if shape.evecs.shape != (n, len(shape.evals)) or len(shape.mass) != n:
        raise ValueError("inconsistent array shapes")
    _check_finite(shape)
    return shape


def _check_finite(shape: SpectralShape) -> None:
    """Raise ``ValueError`` naming the first array of a cached ``shape`` that holds NaN / Inf
    (a damaged entry that still unpacks would change every score silently)."""
    arrays = {"verts": shape.verts, "mass": shape.mass, "evals": shape.evals, "evecs": shape.evecs}
    for tag, mat in (("gradX", shape.gradX), ("gradY", shape.gradY)):
        if mat is not None:
            arrays[tag] = mat.data
    arrays.update({f"feature {k}": v for k, v in shape.features.items()})
    for tag, value in arrays.items():
        if np.issubdtype(np.asarray(value).dtype, np.floating) and not np.isfinite(value).all():
            raise ValueError(f"non-finite values in {tag}")
