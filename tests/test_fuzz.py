"""Fuzzing the input side: random and degenerate meshes, point clouds, shape files and ``.vts``
files. Whatever the input, the readers and the preprocessing either succeed with a valid result
or raise one of the ``rfmnet.errors`` exceptions -- never a crash deep inside numpy, scipy or a
C++ extension.
"""

from __future__ import annotations

import logging
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from rfmnet.data.vts import read_vts
from rfmnet.errors import ConfigError, CorrespondenceError, ShapeError, ShapeReadError
from rfmnet.geometry.checks import clean_shape
from rfmnet.geometry.io import read_shape, write_off
from rfmnet.geometry.preprocess import PreprocessConfig, preprocess_arrays

ALLOWED = (ShapeError, ShapeReadError, CorrespondenceError, ConfigError)
FUZZ = settings(
    max_examples=int(os.environ.get("RFMNET_FUZZ_EXAMPLES", "40")),
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


@pytest.fixture(autouse=True)
def _quiet():
    """Repairs log warnings on almost every example; keep the output readable."""
    logger = logging.getLogger("rfmnet")
    level = logger.level
    logger.setLevel(logging.ERROR)
    yield
    logger.setLevel(level)


# A few coordinate values, so that duplicates, collinear and coplanar points are common.
coord = st.one_of(
    st.sampled_from([0.0, 1.0, -1.0, 0.5, 2.0, 1e-3, 1e3]),
    st.floats(-10, 10, allow_nan=False),
)
special = st.sampled_from([np.nan, np.inf, -np.inf, 1e300, 1e-300])


@st.composite
def geometry(draw, cloud: bool | None = None):
    """``(verts [V, 3], faces [F, 3])`` with random, possibly repeated and invalid, indices."""
    n = draw(st.integers(1, 14))
    pts = draw(st.lists(st.tuples(coord, coord, coord), min_size=n, max_size=n))
    verts = np.array(pts, dtype=np.float64).reshape(n, 3)
    kind = draw(st.sampled_from(["plain", "collinear", "planar", "special"]))
    if kind == "collinear":
        verts = np.outer(verts[:, 0], [1.0, 2.0, -0.5])
    elif kind == "planar":
        verts[:, 2] = 0.0
    elif kind == "special":
        verts[draw(st.integers(0, n - 1)), draw(st.integers(0, 2))] = draw(special)
    is_cloud = draw(st.booleans()) if cloud is None else cloud
    if is_cloud:
        return verts, np.zeros((0, 3), np.int64)
    n_faces = draw(st.integers(1, 20))
    hi = n + draw(st.sampled_from([0, 0, 0, 1]))  # sometimes one index out of range
    faces = draw(
        st.lists(
            st.tuples(*[st.integers(-1 if hi > n else 0, hi - 1)] * 3),
            min_size=n_faces,
            max_size=n_faces,
        )
    )
    return verts, np.array(faces, dtype=np.int64).reshape(-1, 3)


@st.composite
def sphere_like(draw):
    """A real closed mesh (or its cloud) with random damage: merged, moved or dropped pieces."""
    import trimesh

    m = trimesh.creation.icosphere(draw(st.integers(0, 1)))
    verts = np.asarray(m.vertices, dtype=np.float64).copy()
    faces = np.asarray(m.faces, dtype=np.int64).copy()
    n_damage = draw(st.integers(0, 4))
    for _ in range(n_damage):
        what = draw(st.sampled_from(["collapse", "dup_face", "drop_face", "flip", "move", "fin"]))
        f = draw(st.integers(0, len(faces) - 1))
        if what == "collapse":  # a vertex onto another: degenerate faces, duplicates
            a, b = draw(st.integers(0, len(verts) - 1)), draw(st.integers(0, len(verts) - 1))
            verts[a] = verts[b]
        elif what == "dup_face":
            faces = np.concatenate([faces, faces[f : f + 1]])
        elif what == "drop_face" and len(faces) > 1:
            faces = np.delete(faces, f, axis=0)
        elif what == "flip":
            faces[f] = faces[f][::-1]
        elif what == "move":
            verts[draw(st.integers(0, len(verts) - 1))] *= draw(st.floats(-3, 3))
        elif what == "fin":  # a third face on an edge: non-manifold
            verts = np.concatenate([verts, verts[faces[f]].mean(0, keepdims=True) * 1.5])
            faces = np.concatenate([faces, [[faces[f, 0], faces[f, 1], len(verts) - 1]]])
    if draw(st.booleans()):
        return verts, np.zeros((0, 3), np.int64)
    return verts, faces


def _check_clean(verts, faces, components):
    try:
        clean = clean_shape(verts, faces, components=components)
    except ALLOWED:
        return None
    n_in = len(verts)
    assert clean.vertex_map.shape == (n_in,)
    assert np.isfinite(clean.verts).all()
    kept = clean.vertex_map >= 0
    assert clean.vertex_map.max() < len(clean.verts)
    # every surviving input vertex sits where its representative is
    np.testing.assert_allclose(clean.verts[clean.vertex_map[kept]], verts[kept], atol=1e-6)
    if len(clean.faces):
        assert clean.faces.min() >= 0 and clean.faces.max() < len(clean.verts)
        f = clean.faces
        assert ((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])).all()
    return clean


@FUZZ
@given(geometry(), st.sampled_from(["error", "largest", "keep"]))
def test_clean_shape_random_geometry(geom, components):
    verts, faces = geom
    _check_clean(verts, faces, components)


@FUZZ
@given(
    st.one_of(geometry(), sphere_like()),
    st.integers(1, 6),
    st.booleans(),
    st.sampled_from(["error", "largest", "keep"]),
)
def test_preprocess_random_geometry(geom, k, gradients, components):
    verts, faces = geom
    cfg = PreprocessConfig(k=k, gradients=gradients, components=components, cloud_neighbors=8)
    try:
        s = preprocess_arrays(verts, faces, cfg, name="fuzz")
    except ALLOWED as exc:
        event(f"{type(exc).__name__}: {' '.join(str(exc).split()[1:4])}")
        return
    event("preprocessed")
    assert s.evals.shape == (k,) and s.evecs.shape == (s.n_verts, k)
    assert np.isfinite(s.evals).all() and np.isfinite(s.evecs).all()
    assert (s.evals >= 0).all() and (s.mass > 0).all()


def _off_text(draw) -> str:
    """An OFF-like text: a header, then random vertex and face lines, with random damage."""
    n_v = draw(st.integers(0, 6))
    n_f = draw(st.integers(0, 4))
    token = st.one_of(
        st.integers(-3, 8).map(str),
        st.floats(-2, 2, allow_nan=False).map(repr),
        st.sampled_from(["nan", "inf", "x", "1e999", "99999999999999999999", "#", "3.5"]),
    )
    header = draw(st.sampled_from(["OFF", "COFF", "NOFF", "off", "OFF BINARY", "4OFF", "PLY"]))
    counts = f"{draw(st.integers(-1, 8))} {draw(st.integers(-1, 5))} 0"
    lines = [f"{header} {counts}" if draw(st.booleans()) else f"{header}\n{counts}"]
    for _ in range(n_v):
        lines.append(" ".join(draw(st.lists(token, min_size=2, max_size=7))))
    for _ in range(n_f):
        lines.append(" ".join(draw(st.lists(token, min_size=1, max_size=6))))
    if draw(st.booleans()):
        lines.insert(draw(st.integers(0, len(lines))), "# a comment")
    return "\n".join(lines) + draw(st.sampled_from(["\n", "", "\n\n"]))


@st.composite
def off_texts(draw):
    return _off_text(draw)


def _check_read(path):
    try:
        verts, faces = read_shape(path)
    except ShapeReadError as exc:
        assert str(path.name) in str(exc) or "does not exist" in str(exc)
        return
    assert verts.dtype == np.float64 and verts.ndim == 2 and verts.shape[1] == 3
    assert faces.dtype == np.int64 and faces.ndim == 2 and faces.shape[1] == 3
    if len(faces):
        assert faces.min() >= 0 and faces.max() < len(verts)


@FUZZ
@given(off_texts())
def test_read_random_off_text(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("off") / "shape.off"
    path.write_text(text)
    _check_read(path)


def _valid_file_bytes(tmp, suffix: str, cloud: bool) -> bytes:
    import trimesh

    m = trimesh.creation.icosphere(0)
    path = tmp / f"valid{suffix}"
    if suffix == ".off":
        write_off(path, m.vertices, None if cloud else m.faces)
    elif cloud:
        trimesh.PointCloud(m.vertices).export(path)
    else:
        m.export(path)
    return path.read_bytes()


@FUZZ
@given(
    st.sampled_from([".off", ".ply", ".obj"]),
    st.booleans(),
    st.sampled_from(["truncate", "flip_bytes", "garbage", "insert"]),
    st.data(),
)
def test_read_damaged_files(tmp_path_factory, suffix, cloud, damage, data):
    tmp = tmp_path_factory.mktemp("damaged")
    raw = bytearray(_valid_file_bytes(tmp, suffix, cloud))
    if damage == "truncate":
        raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
    elif damage == "flip_bytes":
        for _ in range(data.draw(st.integers(1, 8))):
            raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    elif damage == "garbage":
        raw = bytearray(data.draw(st.binary(min_size=0, max_size=400)))
    else:
        at = data.draw(st.integers(0, len(raw)))
        raw[at:at] = data.draw(st.sampled_from([b"\n", b" x ", b"\x00\xff", b"\n3 0 1\n", b"-1"]))
    path = tmp / f"damaged{suffix}"
    path.write_bytes(bytes(raw))
    _check_read(path)


@FUZZ
@given(
    st.lists(
        st.one_of(
            st.integers(-2, 12).map(str),
            st.sampled_from(["1.0", "2.5", "nan", "inf", "abc", "1e40", "", "   ", "-0"]),
        ),
        max_size=12,
    ),
    st.integers(1, 10),
    st.booleans(),
)
def test_read_random_vts(tmp_path_factory, tokens, n_verts, binary_junk):
    path = tmp_path_factory.mktemp("vts") / "shape.vts"
    data = "\n".join(tokens).encode()
    if binary_junk:
        data += b"\xff\xfe\x00"
    path.write_bytes(data)
    try:
        idx = read_vts(path, n_verts)
    except CorrespondenceError as exc:
        assert "shape.vts" in str(exc)
        return
    assert idx.dtype == np.int64 and len(idx) > 0
    assert idx.min() >= 0 and idx.max() < n_verts
