"""Operator cache: hits, keys, corrupt entries, concurrent writers, parallel preprocessing."""

from __future__ import annotations

import logging
import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict

import numpy as np
import pytest
import trimesh

from rfmnet.atomic import atomic_write_bytes
from rfmnet.errors import ConfigError
from rfmnet.geometry import preprocess as preprocess_mod
from rfmnet.geometry.cache import OperatorCache, cache_key, default_cache_dir
from rfmnet.geometry.io import read_shape, write_off
from rfmnet.geometry.preprocess import (
    PreprocessConfig,
    key_options,
    load_shape,
    preprocess_arrays,
    preprocess_files,
)

CFG = PreprocessConfig(k=12)


def blob(subdivisions: int = 2, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.creation.icosphere(subdivisions)
    v = np.asarray(m.vertices, dtype=np.float64)
    a = np.random.default_rng(seed).uniform(0.1, 0.3, 3)
    v = v * (1 + a[0] * np.sin(2 * v[:, [0]] + a[1]) * np.cos(v[:, [1]]) + a[2] * v[:, [2]] ** 3)
    return v, np.asarray(m.faces, dtype=np.int64)


@pytest.fixture
def shape_file(tmp_path):
    path = tmp_path / "shapes" / "blob.off"
    write_off(path, *blob())
    return path


@pytest.fixture
def cache(tmp_path):
    return OperatorCache(tmp_path / "ops")


def _count_eigen(monkeypatch, fail: bool = False):
    calls = []
    real = preprocess_mod.eigendecomposition

    def counted(*args, **kwargs):
        calls.append(1)
        if fail:
            raise AssertionError("eigendecomposition called although the cache should hit")
        return real(*args, **kwargs)

    monkeypatch.setattr(preprocess_mod, "eigendecomposition", counted)
    return calls


def _assert_same(a, b):
    for name in ("verts", "faces", "mass", "evals", "evecs", "vertex_map"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert getattr(a, name).dtype == getattr(b, name).dtype, name
    assert a.area == b.area
    for g in ("gradX", "gradY"):
        ga, gb = getattr(a, g), getattr(b, g)
        assert (ga is None) == (gb is None)
        if ga is not None:
            np.testing.assert_allclose(ga.toarray(), gb.toarray(), rtol=1e-6, atol=1e-7)
    assert a.features.keys() == b.features.keys()


def _sign_aligned(a, b, mass):
    """``b``'s eigenvectors with the signs of ``a``'s."""
    s = np.sign(np.einsum("vk,v,vk->k", a.astype(np.float64), mass, b.astype(np.float64)))
    return b * s


def _assert_recomputed(a, b):
    """Same shape computed twice: ARPACK's start vector differs between calls, so eigenpairs
    agree to round-off and up to sign."""
    np.testing.assert_array_equal(a.verts, b.verts)
    np.testing.assert_array_equal(a.mass, b.mass)
    np.testing.assert_allclose(a.evals, b.evals, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(_sign_aligned(a.evecs, b.evecs, a.mass), a.evecs, atol=1e-4)
    if a.gradX is not None:
        np.testing.assert_allclose(a.gradX.toarray(), b.gradX.toarray(), atol=1e-6)


def _key(path, cfg=CFG):
    return cache_key(*read_shape(path), key_options(cfg))


def test_second_load_hits_the_cache(shape_file, cache, monkeypatch):
    first = load_shape(shape_file, CFG, cache)
    assert cache.path(_key(shape_file)).is_file()
    _count_eigen(monkeypatch, fail=True)
    second = load_shape(shape_file, CFG, cache)
    assert second.name == "blob"
    _assert_same(first, second)


def test_same_geometry_under_another_name_reuses_the_entry(shape_file, cache, monkeypatch):
    load_shape(shape_file, CFG, cache)
    twin = shape_file.with_name("twin.off")
    twin.write_bytes(shape_file.read_bytes())
    _count_eigen(monkeypatch, fail=True)
    assert load_shape(twin, CFG, cache).name == "twin"


@pytest.mark.parametrize(
    "damage", ["truncate", "garbage", "empty", "other_key", "no_arrays", "nan_evecs", "inf_grad"]
)
def test_corrupt_entry_warns_recomputes_and_is_repaired(
    shape_file, cache, monkeypatch, caplog, damage
):
    reference = load_shape(shape_file, CFG, cache)
    entry = cache.path(_key(shape_file))
    raw = entry.read_bytes()
    if damage == "truncate":
        entry.write_bytes(raw[: len(raw) // 2])
    elif damage == "garbage":
        entry.write_bytes(np.random.default_rng(0).bytes(len(raw)))
    elif damage == "empty":
        entry.write_bytes(b"")
    elif damage == "other_key":  # a valid entry of another shape under this name
        other = shape_file.with_name("other.off")
        write_off(other, *blob(seed=1))
        load_shape(other, CFG, cache)
        entry.write_bytes(cache.path(_key(other)).read_bytes())
    elif damage in ("nan_evecs", "inf_grad"):  # readable, right key, but not finite
        with np.load(entry) as z:
            arrays = dict(z)
        field = "evecs" if damage == "nan_evecs" else "gradX_data"
        arrays[field] = arrays[field].copy()
        arrays[field].flat[7] = np.nan if damage == "nan_evecs" else np.inf
        with open(entry, "wb") as fh:
            np.savez(fh, **arrays)
    else:
        np.savez(entry, key=np.array(_key(shape_file)), version=np.array(1))
    calls = _count_eigen(monkeypatch)
    with caplog.at_level(logging.WARNING, logger="rfmnet.geometry.cache"):
        again = load_shape(shape_file, CFG, cache)
    assert calls == [1]
    assert "unreadable" in caplog.text and "recomputing" in caplog.text
    _assert_recomputed(reference, again)
    caplog.clear()
    repaired = cache.load(_key(shape_file))  # the entry was rewritten
    assert repaired is not None and not caplog.text
    _assert_same(again, repaired)


def test_cache_key_depends_on_geometry_and_every_option(shape_file):
    v, f = read_shape(shape_file)
    base = cache_key(v, f, asdict(CFG))
    assert len(base) == 32 and int(base, 16) >= 0
    assert cache_key(v.copy(), f.copy(), dict(reversed(asdict(CFG).items()))) == base
    assert cache_key(v, f, asdict(PreprocessConfig(k=13))) != base
    assert cache_key(v, f, asdict(PreprocessConfig(k=12, gradients=False))) != base
    assert cache_key(v, f, asdict(PreprocessConfig(k=12, components="largest"))) != base
    v2 = v.copy()
    v2[0, 0] += 1e-9
    assert cache_key(v2, f, asdict(CFG)) != base
    assert cache_key(v, f[::-1], asdict(CFG)) != base


def test_different_k_is_a_different_entry(shape_file, cache):
    a = load_shape(shape_file, PreprocessConfig(k=8, gradients=False), cache)
    b = load_shape(shape_file, PreprocessConfig(k=12, gradients=False), cache)
    assert a.k == 8 and b.k == 12
    assert len(list(cache.root.glob("*.npz"))) == 2


def test_round_trip_keeps_features_and_missing_fields(cache):
    v, f = blob()
    s = preprocess_arrays(v, f, PreprocessConfig(k=6, gradients=False))
    s.features["extra"] = np.arange(len(v) * 2, dtype=np.float32).reshape(-1, 2)
    s.vertex_map = None
    cache.save("k1", s)
    back = cache.load("k1")
    assert back.gradX is None and back.vertex_map is None
    np.testing.assert_array_equal(back.features["extra"], s.features["extra"])
    np.testing.assert_array_equal(back.evecs, s.evecs)


def test_disabled_cache_and_default_folder(tmp_path, monkeypatch):
    off = OperatorCache(None)
    assert off.path("x") is None and off.load("x") is None
    off.save("x", preprocess_arrays(*blob(1), PreprocessConfig(k=3, gradients=False)))
    monkeypatch.setenv("RFMNET_CACHE", str(tmp_path / "here"))
    assert default_cache_dir() == tmp_path / "here"
    monkeypatch.delenv("RFMNET_CACHE")
    assert default_cache_dir().parts[-3:] == (".cache", "rfmnet", "operators")


def test_concurrent_writers_leave_a_readable_entry(cache, caplog):
    """Two spawned processes rewrite one entry many times while this one reads it: every read
    sees a complete entry (temp file + atomic rename), and no temp file is left behind. The
    workers write the bytes that ``OperatorCache.save`` produces through the same
    ``atomic_write_bytes`` (so they need not import torch, which would take seconds)."""
    s = preprocess_arrays(*blob(), PreprocessConfig(k=10, gradients=True))
    key = "concurrent"
    cache.save(key, s)
    entry = cache.path(key)
    data = entry.read_bytes()
    n_writes = 200
    reads = 0
    with ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as pool:
        futures = [pool.submit(atomic_write_bytes, entry, data) for _ in range(n_writes)]
        with caplog.at_level(logging.WARNING, logger="rfmnet.geometry.cache"):
            while not all(fut.done() for fut in futures):
                writing = any(fut.done() for fut in futures)  # the writers have started
                assert cache.load(key) is not None, caplog.text
                reads += writing
        for fut in futures:
            fut.result()
    assert not caplog.text
    _assert_same(s, cache.load(key))
    assert [p.name for p in cache.root.iterdir()] == [f"{key}.npz"]
    assert reads > 0  # some reads overlapped the writes


def test_parallel_preprocessing_equals_serial(tmp_path):
    paths = []
    for i in range(3):
        paths.append(tmp_path / f"s{i}.off")
        write_off(paths[-1], *blob(seed=i))
    cfg = PreprocessConfig(k=10)
    serial = preprocess_files(paths, cfg, None, n_workers=1, progress=False)
    cache = OperatorCache(tmp_path / "c")
    parallel = preprocess_files(paths, cfg, cache, n_workers=2, progress=False)
    assert [s.name for s in parallel] == ["s0", "s1", "s2"]
    for a, b in zip(serial, parallel, strict=True):
        _assert_recomputed(a, b)
    # the workers wrote the cache: a serial run over it returns exactly what they computed
    again = preprocess_files(paths, cfg, cache, n_workers=1, progress=False)
    for a, b in zip(parallel, again, strict=True):
        _assert_same(a, b)


def test_options_added_later_keep_the_earlier_keys_at_their_old_behaviour():
    from dataclasses import asdict, replace

    from rfmnet.geometry.preprocess import PreprocessConfig, key_options

    old = replace(PreprocessConfig(), mesh_normals="area")  # the operators of format 2
    later = ("cloud_gradient", "mesh_normals", "reference_area")
    before = {k: v for k, v in asdict(old).items() if k not in later}  # format 2's options
    assert key_options(old) == before
    assert key_options(replace(old, cloud_gradient="ring"))["cloud_gradient"] == "ring"
    # a partial shape scaled by its full shape's area is another entry than the same file alone
    assert key_options(replace(old, reference_area=2.5))["reference_area"] == 2.5
    assert key_options(replace(old, reference_area=2.5), cloud=True)["reference_area"] == 2.5
    assert key_options(replace(old, reference_area=2.5), cloud=True, faceless=True) == before
    # the default normals are new operators for meshes (a new key), nothing new for clouds
    assert key_options(PreprocessConfig())["mesh_normals"] == "unit"
    assert key_options(PreprocessConfig(), cloud=True) == before
    with pytest.raises(ConfigError, match="mesh_normals"):
        PreprocessConfig(mesh_normals="angle")
    with pytest.raises(ConfigError, match="cloud_gradient"):
        PreprocessConfig(cloud_gradient="delaunay")
