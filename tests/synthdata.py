"""Small synthetic datasets in the community layout, made on the fly (shared by the tests).

``write_dataset`` writes a family of deformed, re-indexed copies of one asymmetric template with
exact ground truth (row r of every ``.vts`` is template vertex r), so a test can check that the
ground-truth map evaluates to zero error and a random map to a large one. (A module of its own,
not ``conftest``: several test folders have a ``conftest.py`` and only one can be imported under
that name.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from rfmnet.geometry.io import write_off


def template_mesh(subdivisions: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """An asymmetric bumpy blob: icosphere with a smooth, non-symmetric radial displacement."""
    m = trimesh.creation.icosphere(subdivisions)
    v = np.asarray(m.vertices, dtype=np.float64)
    x, y, z = v.T
    bump = 0.1 * np.exp(-((x - 0.7) ** 2) * 4)
    r = 1 + 0.25 * np.sin(2 * x + 0.5) * np.cos(y) + 0.15 * z**3 + bump
    v = v * r[:, None] * np.array([1.6, 1.0, 0.8])
    return v, np.asarray(m.faces, dtype=np.int64)


def deform(v: np.ndarray, rng: np.random.Generator, amount: float = 0.15) -> np.ndarray:
    """Smooth, near-isometric-ish non-rigid deformation: a bend plus a twist plus a rotation."""
    x, y, z = v.T
    a, b = rng.uniform(-amount, amount, 2)
    bent = np.stack([x, y + a * x**2, z + b * x * y], axis=1)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return bent @ q.T * rng.uniform(0.5, 2.0) + rng.normal(size=3)


def write_dataset(
    root: Path,
    name: str,
    n_shapes: int = 4,
    subdivisions: int = 3,
    seed: int = 0,
    cloud: bool = False,
    split: tuple[int, ...] | None = None,
) -> Path:
    """Write ``root/name`` in the community layout and return it.

    ``split``: ``(n_train, n_test)`` writes ``train.txt`` / ``test.txt`` (the first shapes, then
    the next ones); ``(n_train, n_test, n_val)`` also ``val.txt`` (the shapes after those)."""
    rng = np.random.default_rng(seed)
    v0, f0 = template_mesh(subdivisions)
    folder = root / name
    (folder / "off").mkdir(parents=True, exist_ok=True)
    (folder / "corres").mkdir(exist_ok=True)
    names = []
    for s in range(n_shapes):
        perm = rng.permutation(len(v0))  # new vertex p holds template vertex perm[p]
        inv = np.argsort(perm)
        v = deform(v0, rng)[perm]
        f = inv[f0]
        shape = f"shape_{s:03d}"
        names.append(shape)
        write_off(folder / "off" / f"{shape}.off", v, None if cloud else f)
        np.savetxt(folder / "corres" / f"{shape}.vts", inv + 1, fmt="%d")
    if split is not None:
        (folder / "train.txt").write_text("\n".join(names[: split[0]]) + "\n")
        (folder / "test.txt").write_text("\n".join(names[split[0] : sum(split[:2])]) + "\n")
        if len(split) > 2:
            (folder / "val.txt").write_text("\n".join(names[sum(split[:2]) :]) + "\n")
    return folder


def write_partial_datasets(
    root: Path, full_name: str = "SHREC16_null", partial: dict[str, str] | None = None
) -> Path:
    """Full shapes ``cat`` / ``dog`` (``root/full_name``, no ``.vts``) and two halves of each as
    the partial shapes of every folder of ``partial`` (``{folder: name prefix}``, default the
    SHREC'16 cuts and holes), named ``<prefix>_<full>_shape_<c>`` with a ``.vts`` of 1-based
    full-shape vertices. Returns the full shapes' folder."""
    from rfmnet.geometry.io import read_shape

    partial = partial or {"SHREC16_cuts": "cuts", "SHREC16_holes": "holes"}
    full = write_dataset(root, full_name, n_shapes=2, seed=3)
    for old, new in {"shape_000": "cat", "shape_001": "dog"}.items():
        (full / "off" / f"{old}.off").rename(full / "off" / f"{new}.off")
        (full / "corres" / f"{old}.vts").unlink()
    for folder_name, prefix in partial.items():
        folder = root / folder_name
        (folder / "off").mkdir(parents=True)
        (folder / "corres").mkdir()
        for new in ("cat", "dog"):
            v, f = read_shape(full / "off" / f"{new}.off")
            for c, side in enumerate((1.0, -1.0)):
                keep = side * v[:, 0] > -0.2 * np.abs(v[:, 0]).max()
                kept_f = f[keep[f].all(1)]
                used = np.unique(kept_f)
                remap = -np.ones(len(v), np.int64)
                remap[used] = np.arange(len(used))
                name = f"{prefix}_{new}_shape_{c}"
                write_off(folder / "off" / f"{name}.off", v[used], remap[kept_f])
                np.savetxt(folder / "corres" / f"{name}.vts", used + 1, fmt="%d")
    return full
