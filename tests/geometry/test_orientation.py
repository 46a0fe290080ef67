"""Outward normals of point clouds (also where parts come close) and outward, consistent face
winding of meshes: the inputs that made DiffusionNet see mirrored shapes."""

import logging

import numpy as np
import pytest
import trimesh

from rfmnet.geometry.checks import clean_shape
from rfmnet.geometry.gradients import point_cloud_normals, vertex_normals
from rfmnet.geometry.orientation import orient_faces
from rfmnet.geometry.preprocess import PreprocessConfig, preprocess_arrays


def sphere_points(n, rng, center=(0.0, 0.0, 0.0), radius=1.0):
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return radius * p + np.asarray(center), p


def torus_points(n, rng, big=1.0, small=0.3):
    # area-uniform: accept v with probability (big + small cos v) / (big + small)
    u, v = [], []
    while len(u) < n:
        uu, vv = rng.uniform(0, 2 * np.pi, (2, 2 * n))
        keep = rng.uniform(0, 1, 2 * n) < (big + small * np.cos(vv)) / (big + small)
        u.extend(uu[keep])
        v.extend(vv[keep])
    u, v = np.array(u[:n]), np.array(v[:n])
    ring = np.stack([np.cos(u), np.sin(u), np.zeros(n)], 1)
    normal = np.cos(v)[:, None] * ring + np.sin(v)[:, None] * np.array([0, 0, 1.0])
    return big * ring + small * normal, normal


def capsule_points(n, rng, center, radius, half_length):
    """A closed capsule along z: its outward normals."""
    # area of the side vs the two caps: 2 pi r 2h vs 4 pi r^2
    w_side = 2 * half_length / (2 * half_length + 2 * radius)
    n_side = int(round(w_side * n))
    phi = rng.uniform(0, 2 * np.pi, n_side)
    z = rng.uniform(-half_length, half_length, n_side)
    side_n = np.stack([np.cos(phi), np.sin(phi), np.zeros(n_side)], 1)
    side_p = radius * side_n + np.stack([np.zeros(n_side), np.zeros(n_side), z], 1)
    cap_p, cap_n = sphere_points(n - n_side, rng, radius=radius)
    cap_p[:, 2] += np.sign(cap_n[:, 2]) * half_length
    return np.concatenate([side_p, cap_p]) + center, np.concatenate([side_n, cap_n])


def ellipsoid_points(n, rng, axes):
    """Points on an ellipsoid (area-uniform by rejection) and their outward normals."""
    p, _ = sphere_points(4 * n, rng)
    x = p * axes
    normal = p / axes
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    jac = np.prod(axes) * np.linalg.norm(p / axes, axis=1)  # area element of the mapping
    keep = rng.uniform(0, jac.max(), len(p)) < jac
    return x[keep][:n], normal[keep][:n]


def outward_fraction(points, truth):
    est = point_cloud_normals(points)
    return float(np.mean(np.einsum("ij,ij->i", est, truth) > 0))


@pytest.mark.parametrize("shape", ["sphere", "torus", "arm_near_torso", "two_close_spheres"])
def test_cloud_normals_point_outward(shape):
    rng = np.random.default_rng(0)
    if shape == "sphere":
        p, n = sphere_points(2000, rng)
    elif shape == "torus":
        p, n = torus_points(3000, rng)
    elif shape == "arm_near_torso":
        # a torso and an arm hanging 0.02 beside it: much closer than a 30-point neighbourhood
        tp, tn = ellipsoid_points(3000, rng, np.array([0.3, 0.2, 0.8]))
        ap, an = capsule_points(1200, rng, np.array([0.3 + 0.02 + 0.06, 0.0, 0.1]), 0.06, 0.45)
        p, n = np.concatenate([tp, ap]), np.concatenate([tn, an])
    else:
        ap, an = sphere_points(1500, rng, center=(-0.51, 0, 0), radius=0.5)
        bp, bn = sphere_points(1500, rng, center=(0.51, 0, 0), radius=0.5)
        p, n = np.concatenate([ap, bp]), np.concatenate([an, bn])
    perm = rng.permutation(len(p))  # clouds come in any order
    assert outward_fraction(p[perm], n[perm]) >= 0.995


def test_cloud_and_mesh_normals_of_one_surface_agree():
    m = trimesh.creation.icosphere(subdivisions=4)
    v = np.asarray(m.vertices) * np.array([1.0, 0.6, 1.4])
    v[:, 0] += 0.3 * np.sin(3 * v[:, 2])  # not star-shaped around the centroid everywhere
    mesh_n = vertex_normals(v, np.asarray(m.faces))
    cloud_n = point_cloud_normals(v)
    assert np.mean(np.einsum("ij,ij->i", mesh_n, cloud_n) > 0) >= 0.999


def test_open_clouds_are_consistent_and_a_flat_one_warns(caplog):
    rng = np.random.default_rng(1)
    p, n = sphere_points(3000, rng)
    keep = p[:, 2] > 0.2  # a cap, as a partial scan: its convex side is the outside
    assert outward_fraction(p[keep], n[keep]) >= 0.995
    flat = np.c_[rng.uniform(-1, 1, (1000, 2)), 1e-3 * rng.normal(size=1000)]
    with caplog.at_level(logging.WARNING, logger="rfmnet.geometry.orientation"):
        est = point_cloud_normals(flat)
    assert np.abs(est[:, 2]).min() > 0.9
    assert (est[:, 2] > 0).all() or (est[:, 2] < 0).all()  # one consistent side
    assert "open or flat" in caplog.text


def winding_outward(v, f):
    c = v.mean(0)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return np.einsum("ij,ij->i", fn, v[f].mean(1) - c) > 0


def test_faces_are_wound_consistently_and_outward():
    m = trimesh.creation.icosphere(subdivisions=3)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    assert winding_outward(v, f).all()
    assert orient_faces(v, f)[1] == 0
    rng = np.random.default_rng(0)
    flip = rng.random(len(f)) < 0.3
    mixed = np.where(flip[:, None], f[:, ::-1], f)
    fixed, n = orient_faces(v, mixed)
    assert n == flip.sum() and winding_outward(v, fixed).all()
    inward, n = orient_faces(v, f[:, ::-1])
    assert n == len(f) and winding_outward(v, inward).all()
    # an open mesh keeps the side most of its faces had
    cap = f[v[f].mean(1)[:, 2] > 0.0]
    few = cap.copy()
    few[:5] = few[:5, ::-1]
    fixed, n = orient_faces(v, few)
    assert n == 5 and np.array_equal(fixed, cap)


def test_an_inward_mesh_gives_the_same_operators_with_a_note():
    m = trimesh.creation.icosphere(subdivisions=3)
    v = np.asarray(m.vertices) * np.array([1.3, 1.0, 0.7])
    f = np.asarray(m.faces)
    clean = clean_shape(v, f[:, ::-1])
    assert any("reoriented" in note for note in clean.notes)
    cfg = PreprocessConfig(k=10)
    a = preprocess_arrays(v, f, cfg)
    b = preprocess_arrays(v, f[:, ::-1], cfg)
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_allclose(a.gradX.toarray(), b.gradX.toarray())
    np.testing.assert_allclose(a.gradY.toarray(), b.gradY.toarray())
