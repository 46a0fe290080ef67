"""Shape I/O: OFF variants, PLY and OBJ through trimesh, clear errors for bad files, atomic
writes."""

from __future__ import annotations

import os

import numpy as np
import pytest
import trimesh

from rfmnet.errors import ShapeReadError
from rfmnet.geometry.io import read_shape, write_off

# A unit square (two triangles) plus an apex: 5 vertices, written as one quad and four triangles.
PYRAMID_V = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 0.8]], dtype=np.float64
)
PYRAMID_QUAD = [0, 3, 2, 1]
PYRAMID_TRIS = [[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]]
# fan triangulation of the quad (a, b, c, d) -> (a, b, c), (a, c, d)
PYRAMID_F = np.array([[0, 3, 2], [0, 2, 1], *PYRAMID_TRIS], dtype=np.int64)


def _write(path, text: str):
    path.write_text(text)
    return path


def _vline(v, extra=""):
    return " ".join(f"{x:g}" for x in v) + extra


def test_off_comments_blank_lines_and_polygons(tmp_path):
    lines = ["OFF  # the keyword", "# a full-line comment", "", "5 5 8"]
    lines += [_vline(v, "   # trailing comment") for v in PYRAMID_V]
    lines += ["4 " + " ".join(map(str, PYRAMID_QUAD))]
    lines += [f"3 {a} {b} {c}" for a, b, c in PYRAMID_TRIS]
    verts, faces = read_shape(_write(tmp_path / "p.off", "\n".join(lines) + "\n"))
    assert verts.dtype == np.float64 and faces.dtype == np.int64
    np.testing.assert_array_equal(verts, PYRAMID_V)
    np.testing.assert_array_equal(faces, PYRAMID_F)


def test_off_counts_on_the_keyword_line(tmp_path):
    body = [_vline(v) for v in PYRAMID_V] + ["3 0 1 4", "3 1 2 4"]
    verts, faces = read_shape(_write(tmp_path / "a.off", "OFF 5 2 0\n" + "\n".join(body)))
    np.testing.assert_array_equal(verts, PYRAMID_V)
    np.testing.assert_array_equal(faces, [[0, 1, 4], [1, 2, 4]])
    # lower-case keyword, counts without the edge count, no trailing newline
    verts2, faces2 = read_shape(_write(tmp_path / "b.off", "off\n5 2\n" + "\n".join(body)))
    np.testing.assert_array_equal(verts2, verts)
    np.testing.assert_array_equal(faces2, faces)


def test_off_pentagon_and_hexagon_are_fan_triangulated(tmp_path):
    ang = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    hexagon = np.stack([np.cos(ang), np.sin(ang), np.zeros(6)], 1)
    text = "OFF\n6 2 0\n" + "\n".join(_vline(v) for v in hexagon) + "\n6 0 1 2 3 4 5\n5 0 1 2 3 4\n"
    _, faces = read_shape(_write(tmp_path / "h.off", text))
    expected = [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5], [0, 1, 2], [0, 2, 3], [0, 3, 4]]
    np.testing.assert_array_equal(faces, expected)


def test_coff_and_noff_extra_columns_are_ignored(tmp_path):
    colors = ["255 0 0 255", "0 255 0 255", "0 0 255 255", "9 9 9 255", "1 2 3 4"]
    coff = "COFF\n5 2 0\n" + "\n".join(
        _vline(v, " " + c) for v, c in zip(PYRAMID_V, colors, strict=True)
    )
    coff += "\n3 0 1 4 255 0 0\n4 0 3 2 1 0 255 0\n"  # face colours too
    verts, faces = read_shape(_write(tmp_path / "c.off", coff))
    np.testing.assert_array_equal(verts, PYRAMID_V)
    np.testing.assert_array_equal(faces, [[0, 1, 4], [0, 3, 2], [0, 2, 1]])
    noff = "NOFF\n5 0 0\n" + "\n".join(_vline(v, " 0 0 1") for v in PYRAMID_V) + "\n"
    verts, faces = read_shape(_write(tmp_path / "n.off", noff))
    np.testing.assert_array_equal(verts, PYRAMID_V)
    assert faces.shape == (0, 3)


def test_faceless_off_is_a_point_cloud(tmp_path):
    pts = np.random.default_rng(0).normal(size=(7, 3))
    write_off(tmp_path / "cloud.off", pts)
    verts, faces = read_shape(tmp_path / "cloud.off")
    np.testing.assert_allclose(verts, pts, rtol=1e-8)
    assert faces.shape == (0, 3) and faces.dtype == np.int64


def test_write_off_round_trip_and_no_temp_files(tmp_path):
    m = trimesh.creation.icosphere(2)
    v = np.asarray(m.vertices) * 3.7 + 1e-3
    f = np.asarray(m.faces)
    out = tmp_path / "sub" / "sphere.off"  # parent created on demand
    write_off(out, v, f)
    verts, faces = read_shape(out)
    np.testing.assert_allclose(verts, v, rtol=1e-8)
    np.testing.assert_array_equal(faces, f)
    write_off(out, v[:5])  # overwrite in place with a point cloud
    verts, faces = read_shape(out)
    assert verts.shape == (5, 3) and faces.shape == (0, 3)
    assert sorted(p.name for p in out.parent.iterdir()) == ["sphere.off"]


@pytest.mark.parametrize("encoding", ["binary", "ascii"])
def test_ply_mesh_keeps_vertex_order_and_unreferenced_vertices(tmp_path, encoding):
    v = np.concatenate([PYRAMID_V, [[9.0, 9.0, 9.0]]])  # vertex 5 is in no face
    m = trimesh.Trimesh(v, PYRAMID_F, process=False)
    path = tmp_path / "p.ply"
    path.write_bytes(trimesh.exchange.ply.export_ply(m, encoding=encoding))
    verts, faces = read_shape(path)
    np.testing.assert_allclose(verts, v, rtol=1e-6)
    np.testing.assert_array_equal(faces, PYRAMID_F)


def test_ply_polygons_and_point_cloud(tmp_path):
    header = (
        "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\n"
        "property float z\n"
    )
    poly = header + "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
    poly += "\n".join(_vline(v) for v in PYRAMID_V) + "\n4 0 3 2 1\n3 0 1 4\n"
    verts, faces = read_shape(_write(tmp_path / "poly.ply", poly))
    np.testing.assert_allclose(verts, PYRAMID_V, rtol=1e-6)
    assert sorted(map(tuple, np.sort(faces, 1))) == [(0, 1, 2), (0, 1, 4), (0, 2, 3)]
    cloud = header + "end_header\n" + "\n".join(_vline(v) for v in PYRAMID_V) + "\n"
    verts, faces = read_shape(_write(tmp_path / "cloud.ply", cloud))
    np.testing.assert_allclose(verts, PYRAMID_V, rtol=1e-6)
    assert faces.shape == (0, 3)


@pytest.mark.filterwarnings("ignore:All-NaN slice:RuntimeWarning")
@pytest.mark.filterwarnings("ignore:invalid value encountered in cast:RuntimeWarning")
def test_obj_mesh_quads_uvs_and_unreferenced_vertices_keep_file_order(tmp_path):
    # Regression: trimesh without maintain_order dropped vertex 2 (in no face) and split
    # vertices with several texture coordinates, which would shift every .vts index.
    text = "\n".join(
        ["# comment", "v 0 0 0", "v 1 0 0", "v 5 5 5", "v 1 1 0", "v 0 1 0", "v 0.5 0.5 0.8"]
        + ["vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1", "vn 0 0 1"]
        + ["f 1/1/1 5/2/1 4/3/1 2/4/1", "f 1/4/1 2/3/1 6/1/1", "f 4/1/1 5/2/1 6/2/1"]
    )
    verts, faces = read_shape(_write(tmp_path / "m.obj", text + "\n"))
    expected_v = [[0, 0, 0], [1, 0, 0], [5, 5, 5], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 0.8]]
    np.testing.assert_allclose(verts, expected_v)
    tris = sorted(map(tuple, np.sort(faces, 1)))
    assert tris == [(0, 1, 3), (0, 1, 5), (0, 3, 4), (3, 4, 5)]


def test_obj_point_cloud(tmp_path):
    verts, faces = read_shape(_write(tmp_path / "c.obj", "v 0 0 0\nv 1 0 0\nv 0 2 0\nv 0 0 3\n"))
    np.testing.assert_allclose(verts, [[0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, 3]])
    assert faces.shape == (0, 3)


@pytest.mark.parametrize("suffix", [".off", ".ply", ".obj"])
def test_binary_garbage_is_a_shape_read_error(tmp_path, suffix):
    path = tmp_path / f"junk{suffix}"
    path.write_bytes(np.random.default_rng(1).bytes(2000))
    with pytest.raises(ShapeReadError, match=f"junk\\{suffix}"):
        read_shape(path)


@pytest.mark.parametrize("suffix", [".off", ".ply", ".obj"])
def test_empty_file_is_a_shape_read_error(tmp_path, suffix):
    path = tmp_path / f"nothing{suffix}"
    path.write_bytes(b"")
    with pytest.raises(ShapeReadError, match=f"nothing\\{suffix}: .*(empty|Not a ply)"):
        read_shape(path)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("OFF\n5 2 0\n0 0 0\n1 0 0\n1 1 0\n", "truncated OFF file.*5 vertices.*3 vertex lines"),
        ("OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "truncated OFF file.*1 face lines"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1\n", "malformed face line"),
        ("OFF\n", "truncated OFF header"),
        ("OFF\nfive 1 0\n", "cannot parse OFF counts"),
        ("OFF\n0 0 0\n", "announces 0 vertices"),
        ("OFF\n2 0 0\n0 0\n1 1\n", "malformed vertex line"),
        ("OFF\n2 0 0\n0 0 0\n1 1 0 7\n", "malformed vertex line"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 1 2 3\n", "0-based and < 3"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 -1\n", "face indices range"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 99999999999999999999999\n", "malformed face"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n4 0 1 2 99999999999999999999999\n", "malformed face"),
        ("4OFF\n1 0 0\n0 0 0 0\n", "not supported"),
        ("ply\nformat ascii 1.0\n", "first line must start with 'OFF'"),
    ],
)
def test_bad_off_files_raise_clear_errors(tmp_path, text, match):
    path = _write(tmp_path / "bad.off", text)
    with pytest.raises(ShapeReadError, match=match) as info:
        read_shape(path)
    assert "bad.off" in str(info.value)


@pytest.mark.parametrize("encoding", ["ascii", "binary"])
@pytest.mark.parametrize("keep", [0.97, 0.5, 0.1])
def test_truncated_ply_is_a_shape_read_error(tmp_path, encoding, keep):
    # Regression: trimesh silently returned the vertices and faces that an ASCII PLY still had.
    data = trimesh.exchange.ply.export_ply(trimesh.creation.icosphere(1), encoding=encoding)
    end = data.index(b"end_header") + len(b"end_header\n")
    path = tmp_path / "cut.ply"
    path.write_bytes(data[: end + int(keep * (len(data) - end))])
    with pytest.raises(ShapeReadError, match="cut.ply"):
        read_shape(path)


def test_obj_with_a_bad_face_index(tmp_path):
    path = _write(tmp_path / "b.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    with pytest.raises(ShapeReadError, match="b.obj"):
        read_shape(path)


def test_missing_file_directory_and_wrong_suffix(tmp_path):
    with pytest.raises(ShapeReadError, match="does not exist"):
        read_shape(tmp_path / "nope.off")
    (tmp_path / "folder.off").mkdir()
    with pytest.raises(ShapeReadError, match="is a folder, not a file"):
        read_shape(tmp_path / "folder.off")
    stl = tmp_path / "mesh.stl"
    trimesh.creation.icosphere(0).export(stl)
    with pytest.raises(ShapeReadError, match=r"unsupported shape format '\.stl'.*\.off, \.ply"):
        read_shape(stl)


def test_read_shape_accepts_str_and_pathlike(tmp_path):
    write_off(tmp_path / "t.off", PYRAMID_V, PYRAMID_F)
    a = read_shape(str(tmp_path / "t.off"))
    b = read_shape(os.fspath(tmp_path / "t.off"))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], PYRAMID_F)
