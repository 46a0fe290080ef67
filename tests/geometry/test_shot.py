"""Tests for the SHOT descriptor (rfmnet.geometry.shot)."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from rfmnet.errors import ShapeError
from rfmnet.geometry.descriptors import DESCRIPTOR_DIMS
from rfmnet.geometry.normalize import normalize
from rfmnet.geometry.shot import shot_descriptors

NO_FACES = np.zeros((0, 3), dtype=np.int64)


def bumpy_ellipsoid(subdivisions: int, sampling_seed: int | None = None):
    """A unit-area, asymmetric bumpy ellipsoid built analytically over an icosphere.

    The surface is ``x ↦ x · r(x) · diag(1.3, 1.0, 0.8)`` on the unit sphere with
    ``r(x) = 1 + Σ_k a_k exp(-‖x - c_k‖² / (2 · 0.3²))`` (30 fixed random bumps). A
    ``sampling_seed`` rotates the icosphere *before* the map, so the surface stays the same while
    its sampling changes.

    Returns:
        ``(verts [V, 3], faces [F, 3])``.
    """
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    x = np.asarray(sphere.vertices, dtype=np.float64)
    if sampling_seed is not None:
        x = x @ Rotation.random(random_state=sampling_seed).as_matrix().T
    rng = np.random.default_rng(0)
    centres = rng.normal(size=(30, 3))
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    amps = rng.uniform(-0.15, 0.15, size=30)
    sq = np.sum((x[:, None, :] - centres[None]) ** 2, axis=-1)  # [V, 30]
    r = 1.0 + np.exp(-sq / (2 * 0.3**2)) @ amps
    verts = x * r[:, None] * np.array([1.3, 1.0, 0.8])
    faces = np.asarray(sphere.faces, dtype=np.int64)
    verts, _, _ = normalize(verts, faces)
    return verts, faces


@pytest.fixture(scope="module")
def coarse():
    return bumpy_ellipsoid(4)  # 2562 vertices


@pytest.fixture(scope="module")
def coarse_desc(coarse):
    return shot_descriptors(*coarse)


def test_shape_dtype_and_unit_norm(coarse, coarse_desc):
    verts, _ = coarse
    assert coarse_desc.shape == (len(verts), 352) == (len(verts), DESCRIPTOR_DIMS["shot"])
    assert coarse_desc.dtype == np.float32
    assert np.all(np.isfinite(coarse_desc))
    assert np.all(coarse_desc >= 0)
    np.testing.assert_allclose(np.linalg.norm(coarse_desc, axis=1), 1.0, atol=1e-5)


def test_n_cos_bins_sets_dimension(coarse):
    desc = shot_descriptors(coarse[0][:300], NO_FACES, radius=0.15, n_cos_bins=5)
    assert desc.shape == (300, 160)


def test_exact_histogram_on_hand_built_neighbourhood():
    """A centre with 12 neighbours whose frame and every interpolation weight are derived by hand.

    With ``R = 1`` the weighted covariance is diagonal (mirror pairs cancel the off-diagonal
    terms) with ``xx = 0.460 > yy = 0.217 > zz = 0.144``; without the ``R - d`` weights the far
    pair Y1/Y2 would make ``e_y`` the x axis. x: 5 of the 8 non-zero projections on ``e_x`` are
    positive, so ``x = +e_x``. z: 4 points lie below the plane and 2 above, so the majority gives
    ``z = -e_z`` (the weighted sum of projections, dominated by U/U', would give ``+e_z``). Then
    ``y = z × x = -e_y`` and the local coordinates are ``(px, -py, -pz)``.
    """
    pts = np.array(
        [
            [0.0, 0.0, 0.0],  # centre
            [0.5, 0.2, 0.0],  # P1
            [0.5, -0.2, 0.0],  # P2
            [-0.7, 0.0, 0.0],  # P3
            [0.2, 0.0, 0.0],  # E
            [0.15, 0.0, -0.1],  # F1
            [-0.15, 0.0, -0.1],  # F2
            [0.0, 0.1, -0.05],  # F3
            [0.0, -0.1, -0.05],  # F4
            [0.1, 0.0, 0.3],  # U
            [-0.1, 0.0, 0.3],  # U'
            [0.0, 0.9, 0.0],  # Y1
            [0.0, -0.9, 0.0],  # Y2
        ]
    )

    def normal_with_cos(c):  # unit normal whose cosine with z = -e_z is c
        return [np.sqrt(1.0 - c * c), 0.0, -c]

    normals = np.tile([0.0, 0.0, 1.0], (len(pts), 1))  # cos = -1 -> cosine bin 0
    normals[1] = normal_with_cos(0.1)  # coordinate (1.1 / 2) * 11 - 0.5 = 5.55 -> bins 5/6
    normals[2] = normal_with_cos(1.0)  # bin 10
    normals[4] = normal_with_cos(-0.5)  # coordinate 2.25 -> bins 2/3

    expected = np.zeros((2, 2, 8, 11))  # [radial, elevation, azimuth, cosine]

    def add(radial, elevation, azimuth, cosine):
        for r_bin, r_w in radial.items():
            for e_bin, e_w in elevation.items():
                for a_bin, a_w in azimuth.items():
                    for c_bin, c_w in cosine.items():
                        expected[r_bin, e_bin, a_bin, c_bin] += r_w * e_w * a_w * c_w

    # Azimuth coordinate φ / 45° - 1/2 (circular), elevation (ψ + 90°) / 90° - 1/2, radius
    # 2 d / R - 1/2, cosine (c + 1) / 2 * 11 - 1/2; the last three are clamped to the end bins.
    def elevation(z_local, d):
        e = (np.arcsin(z_local / d) + np.pi / 2) / (np.pi / 2) - 0.5
        e = min(max(e, 0.0), 1.0)
        return {0: 1.0 - e, 1: e}

    def radial(d):
        r = min(max(2 * d - 0.5, 0.0), 1.0)
        return {0: 1.0 - r, 1: r}

    in_plane = {0: 0.5, 1: 0.5}
    t = np.arctan(0.4) / (np.pi / 4) - 0.5  # φ = +21.8°: coordinate -0.0156
    d_p = np.sqrt(0.29)
    add(radial(d_p), in_plane, {7: 1 + t, 0: -t}, {5: 0.45, 6: 0.55})  # P1: φ = -21.8°
    add(radial(d_p), in_plane, {7: -t, 0: 1 + t}, {10: 1.0})  # P2: φ = +21.8°
    add({0: 0.1, 1: 0.9}, in_plane, {3: 0.5, 4: 0.5}, {0: 1.0})  # P3: φ = 180°, d = 0.7
    add({0: 1.0}, in_plane, {7: 0.5, 0: 0.5}, {2: 0.75, 3: 0.25})  # E: d = 0.2 < R/4
    d_f = np.sqrt(0.0325)  # F1, F2: ψ = +33.7°, elevation coordinate 0.874
    add({0: 1.0}, elevation(0.1, d_f), {7: 0.5, 0: 0.5}, {0: 1.0})  # F1
    add({0: 1.0}, elevation(0.1, d_f), {3: 0.5, 4: 0.5}, {0: 1.0})  # F2
    d_f = np.sqrt(0.0125)  # F3, F4: ψ = +26.6°, elevation coordinate 0.795
    add({0: 1.0}, elevation(0.05, d_f), {5: 0.5, 6: 0.5}, {0: 1.0})  # F3: φ = 270°
    add({0: 1.0}, elevation(0.05, d_f), {1: 0.5, 2: 0.5}, {0: 1.0})  # F4: φ = 90°
    d_u = np.sqrt(0.1)  # U, U': ψ = -71.6° (clamped to the lower bin), radial coordinate 0.132
    add(radial(d_u), {0: 1.0}, {7: 0.5, 0: 0.5}, {0: 1.0})  # U
    add(radial(d_u), {0: 1.0}, {3: 0.5, 4: 0.5}, {0: 1.0})  # U'
    add({1: 1.0}, in_plane, {5: 0.5, 6: 0.5}, {0: 1.0})  # Y1: φ = 270°, d = 0.9
    add({1: 1.0}, in_plane, {1: 0.5, 2: 0.5}, {0: 1.0})  # Y2: φ = 90°
    assert expected.sum() == pytest.approx(12.0)
    assert radial(d_p)[1] == pytest.approx(0.577, abs=1e-3)
    expected = expected.ravel() / np.linalg.norm(expected)

    desc = shot_descriptors(pts, NO_FACES, radius=1.0, normals=normals)
    np.testing.assert_allclose(desc[0], expected, atol=1e-6)


def test_invariant_to_rigid_motion(coarse, coarse_desc):
    verts, faces = coarse
    rot = Rotation.random(random_state=7).as_matrix()
    moved = verts @ rot.T + np.array([0.3, -1.2, 2.5])
    np.testing.assert_allclose(shot_descriptors(moved, faces), coarse_desc, atol=1e-5)


def test_invariant_to_rigid_motion_with_given_normals(coarse):
    verts, faces = coarse
    normals = np.asarray(trimesh.Trimesh(verts, faces, process=False).vertex_normals)
    rot = Rotation.random(random_state=3).as_matrix()
    desc = shot_descriptors(verts, faces, normals=normals)
    moved = shot_descriptors(verts @ rot.T - 0.7, faces, normals=normals @ rot.T)
    np.testing.assert_allclose(moved, desc, atol=1e-5)


def test_invariant_to_vertex_permutation(coarse, coarse_desc):
    verts, faces = coarse
    perm = np.random.default_rng(1).permutation(len(verts))  # new vertex i is old perm[i]
    inverse = np.argsort(perm)
    desc = shot_descriptors(verts[perm], inverse[faces])
    np.testing.assert_allclose(desc, coarse_desc[perm], atol=1e-5)


def test_chunking_does_not_change_the_result(coarse, coarse_desc):
    desc = shot_descriptors(*coarse, chunk_size=333)
    np.testing.assert_allclose(desc, coarse_desc, atol=1e-6)


def test_robust_to_sampling_density():
    """Same surface at 10242 and 2562 vertices, the coarse sampling rotated against the fine one.

    Dissimilarity is ``1 - cosine``. For each fine vertex and its nearest coarse vertex it must be
    below a third of the dissimilarity of random (fine, coarse) pairs. Measured: 0.028 vs 0.141
    (ratio 0.20) at R = 0.06; the bound of 1/3 leaves room for platform noise while a frame or
    binning bug (e.g. no sign disambiguation) breaks it. Half of what is left is SHOT's own
    weakness, the x axis of the frame (largest-eigenvalue direction of a near-isotropic
    covariance) moving with the sampling: with the azimuth summed out the ratio is 0.10.
    """
    fine_verts, fine_faces = bumpy_ellipsoid(5)
    coarse_verts, coarse_faces = bumpy_ellipsoid(4, sampling_seed=1)
    fine_desc = shot_descriptors(fine_verts, fine_faces).astype(np.float64)
    coarse_desc = shot_descriptors(coarse_verts, coarse_faces).astype(np.float64)
    _, nearest = cKDTree(coarse_verts).query(fine_verts)
    random_pairs = np.random.default_rng(2).integers(0, len(coarse_verts), len(fine_verts))
    near = 1.0 - np.sum(fine_desc * coarse_desc[nearest], axis=1).mean()
    rand = 1.0 - np.sum(fine_desc * coarse_desc[random_pairs], axis=1).mean()
    assert near < rand / 3.0, (near, rand)


def test_point_cloud_input(coarse, coarse_desc):
    verts, _ = coarse
    desc = shot_descriptors(verts, NO_FACES)
    assert desc.shape == (len(verts), 352)
    np.testing.assert_allclose(np.linalg.norm(desc, axis=1), 1.0, atol=1e-5)
    # PCA normals oriented away from the centroid agree with the mesh normals on this
    # star-shaped surface, so the descriptors agree with the mesh's.
    assert np.sum(desc * coarse_desc, axis=1).mean() > 0.99
    # faces=None means a point cloud too, and clouds are rigid-motion invariant as well.
    rot = Rotation.random(random_state=5).as_matrix()
    np.testing.assert_allclose(shot_descriptors(verts @ rot.T + 1.0, None), desc, atol=1e-5)


def test_discriminative_on_asymmetric_shape(coarse, coarse_desc):
    verts, _ = coarse
    desc = coarse_desc.astype(np.float64)
    rng = np.random.default_rng(4)
    i, j = rng.integers(0, len(verts), (2, 2000))
    far = np.linalg.norm(verts[i] - verts[j], axis=1) > 0.3  # disjoint supports (> 2R apart)
    dist = np.linalg.norm(desc[i[far]] - desc[j[far]], axis=1)
    assert dist.min() > 1e-3  # no two far-apart points share a descriptor
    assert dist.mean() > 0.2  # and they differ substantially on average (measured: 0.35)


def test_isolated_point_gets_zero_descriptor(coarse, caplog):
    verts, faces = coarse
    verts = np.vstack([verts, [[10.0, 10.0, 10.0]]])  # an unreferenced, far-away vertex
    with caplog.at_level(logging.WARNING, logger="rfmnet.geometry.shot"):
        desc = shot_descriptors(verts, faces)
    assert np.all(np.isfinite(desc))
    np.testing.assert_array_equal(desc[-1], 0.0)
    np.testing.assert_allclose(np.linalg.norm(desc[:-1], axis=1), 1.0, atol=1e-5)
    assert "1 of 2563 vertices" in caplog.text


def test_degenerate_inputs_give_no_nan():
    line = np.stack([np.linspace(0, 1, 50), np.zeros(50), np.zeros(50)], axis=1)
    plane = np.random.default_rng(0).uniform(size=(200, 3)) * np.array([1.0, 1.0, 0.0])
    duplicates = np.repeat(plane[:20], 3, axis=0)
    for pts in (line, plane, duplicates):
        desc = shot_descriptors(pts, NO_FACES, radius=0.2)
        assert np.all(np.isfinite(desc))
        norms = np.linalg.norm(desc, axis=1)
        assert np.all((np.abs(norms - 1) < 1e-5) | (norms == 0))
    assert shot_descriptors(np.zeros((0, 3)), NO_FACES).shape == (0, 352)


@pytest.mark.parametrize(
    ("verts", "faces", "kwargs", "match"),
    [
        (np.zeros((4, 2)), NO_FACES, {}, r"\[V, 3\]"),
        (np.full((4, 3), np.nan), NO_FACES, {}, "NaN"),
        (np.zeros((4, 3)), np.array([[0, 1, 9]]), {}, "only 4 vertices"),
        (np.zeros((4, 3)), NO_FACES, {"radius": 0.0}, "radius"),
        (np.zeros((4, 3)), NO_FACES, {"n_cos_bins": 1}, "n_cos_bins"),
        (np.zeros((4, 3)), NO_FACES, {"normals": np.zeros((3, 3))}, "normals"),
    ],
)
def test_bad_input_raises_shape_error(verts, faces, kwargs, match):
    with pytest.raises(ShapeError, match=match):
        shot_descriptors(verts, faces, **kwargs)
