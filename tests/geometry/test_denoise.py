"""Quadric-fit denoising of point clouds (``rfmnet.geometry.denoise``) and its preprocessing
option ``cloud_denoise``."""

from __future__ import annotations

import numpy as np
import pytest

from rfmnet.errors import ConfigError, ShapeError
from rfmnet.geometry.denoise import denoise_cloud
from rfmnet.geometry.normalize import surface_area
from rfmnet.geometry.preprocess import PreprocessConfig, key_options, preprocess_arrays

NO_FACES = np.zeros((0, 3), np.int64)


def sphere_points(n: int, seed: int = 0) -> np.ndarray:
    """``n`` points spread evenly on the unit sphere (Fibonacci lattice, then a seeded turn)."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5**0.5) * i
    p = np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], 1)
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return p @ q.T


def test_points_on_a_plane_stay_and_a_clean_curved_surface_barely_moves():
    # a plane is its own fit in any frame: every point projects onto itself
    g = np.linspace(-1, 1, 25)
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    plane = np.stack([u, v, 0.3 * u - 0.2 * v + 1.0], 1)
    np.testing.assert_allclose(denoise_cloud(plane, k=20, iterations=2), plane, atol=1e-10)
    # a noise-free sphere: the quadric fit moves each point by well under 1 % of the spacing
    clean = sphere_points(3000)
    spacing = np.sqrt(4 * np.pi / len(clean))
    moved = np.linalg.norm(denoise_cloud(clean, k=30) - clean, axis=1)
    assert moved.max() < 0.01 * spacing


def test_noise_off_the_surface_is_removed_and_the_area_estimate_recovers():
    clean = sphere_points(3000)
    rng = np.random.default_rng(1)
    spacing = np.sqrt(4 * np.pi / len(clean))
    noisy = clean + 0.5 * spacing * rng.standard_normal(clean.shape)
    out = denoise_cloud(noisy, k=30, iterations=1)

    def off(p):
        return np.abs(np.linalg.norm(p, axis=1) - 1).mean()

    assert off(out) < 0.4 * off(noisy)
    # the noise inflates the cloud's area estimate; denoising brings it back near 4 pi
    true = 4 * np.pi
    assert abs(surface_area(noisy, NO_FACES) / true - 1) > 0.2
    assert abs(surface_area(out, NO_FACES) / true - 1) < 0.08


def test_order_is_kept_and_zero_passes_change_nothing():
    rng = np.random.default_rng(2)
    pts = sphere_points(800) + 0.01 * rng.standard_normal((800, 3))
    perm = rng.permutation(len(pts))
    np.testing.assert_allclose(denoise_cloud(pts[perm]), denoise_cloud(pts)[perm], atol=1e-12)
    np.testing.assert_array_equal(denoise_cloud(pts, iterations=0), pts)


@pytest.mark.parametrize(
    "points, kwargs, match",
    [
        (np.zeros((5, 3)), {}, "at least 10"),
        (np.zeros((50, 2)), {}, r"\[V, 3\]"),
        (np.full((50, 3), np.nan), {}, "non-finite"),
        (sphere_points(50), {"k": 5}, "k=5"),
        (sphere_points(50), {"iterations": -1}, "iterations=-1"),
    ],
)
def test_bad_input_is_refused(points, kwargs, match):
    with pytest.raises(ShapeError, match=match):
        denoise_cloud(points, **kwargs)


def test_preprocess_option_denoises_clouds_only_and_keeps_old_cache_keys():
    rng = np.random.default_rng(3)
    cloud = sphere_points(1500) + 0.02 * rng.standard_normal((1500, 3))
    plain = preprocess_arrays(cloud, NO_FACES, PreprocessConfig(k=16, gradients=False))
    den = preprocess_arrays(
        cloud, NO_FACES, PreprocessConfig(k=16, gradients=False, cloud_denoise=1)
    )
    expected = denoise_cloud(cloud, k=30)
    # the denoised points are what is placed: the area estimate comes from them
    assert den.area == pytest.approx(surface_area(expected, NO_FACES), rel=1e-9)
    assert den.area < plain.area
    assert not np.allclose(den.verts, plain.verts, atol=1e-3)

    # off (0) leaves every key as it was, and a file with faces ignores the option
    base = key_options(PreprocessConfig(), cloud=True, faceless=True)
    assert "cloud_denoise" not in base
    assert "cloud_denoise" in key_options(PreprocessConfig(cloud_denoise=1), True, True)
    assert "cloud_denoise" not in key_options(PreprocessConfig(cloud_denoise=1), False, False)


def test_preprocess_option_leaves_meshes_untouched():
    import trimesh

    m = trimesh.creation.icosphere(3)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    a = preprocess_arrays(v, f, PreprocessConfig(k=16, gradients=False))
    b = preprocess_arrays(v, f, PreprocessConfig(k=16, gradients=False, cloud_denoise=2))
    np.testing.assert_array_equal(a.verts, b.verts)
    np.testing.assert_array_equal(a.evecs, b.evecs)


@pytest.mark.parametrize("bad", [-1, 1.5, "yes"])
def test_bad_option_value_is_a_config_error(bad):
    with pytest.raises(ConfigError, match="cloud_denoise"):
        PreprocessConfig(cloud_denoise=bad)
