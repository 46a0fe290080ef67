"""``Spectrum``: construction checks, truncation, the shape-tensor dicts, devices, projection."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rfmnet.data.pairs import shape_tensors
from rfmnet.errors import ShapeError
from rfmnet.fmap import Spectrum
from rfmnet.fmap.functional import spectral_project
from rfmnet.geometry.shape import SpectralShape


def _spectrum(v: int = 12, k: int = 6, seed: int = 0) -> Spectrum:
    g = torch.Generator().manual_seed(seed)
    evals = torch.sort(torch.rand(k, generator=g, dtype=torch.float64)).values
    return Spectrum(
        torch.randn(v, k, generator=g, dtype=torch.float64),
        evals,
        torch.rand(v, generator=g, dtype=torch.float64) + 0.5,
    )


def test_sizes_and_truncate_keep_the_first_eigenpairs_and_the_mass():
    spec = _spectrum(12, 6)
    assert (spec.k, spec.n_verts, spec.batched) == (6, 12, False)
    cut = spec.truncate(4)
    assert isinstance(cut, Spectrum) and (cut.k, cut.n_verts) == (4, 12)
    assert torch.equal(cut.evecs, spec.evecs[:, :4])
    assert torch.equal(cut.evals, spec.evals[:4])
    assert cut.mass is spec.mass
    assert torch.equal(spec.truncate(6).evecs, spec.evecs)
    with pytest.raises(ShapeError, match="6 eigenpairs to k = 7"):
        spec.truncate(7)
    with pytest.raises(ShapeError, match="k = 0"):
        spec.truncate(0)


def test_a_spectrum_is_frozen():
    spec = _spectrum()
    with pytest.raises(AttributeError):
        spec.evecs = spec.evecs[:, :2]


def test_mismatched_tensors_fail_at_construction_with_what_is_wrong():
    spec = _spectrum(12, 6)
    with pytest.raises(ShapeError, match="evecs has 12 rows but mass has 11 entries"):
        Spectrum(spec.evecs, spec.evals, spec.mass[:11])
    with pytest.raises(ShapeError, match="6 eigenvectors but 5 eigenvalues"):
        Spectrum(spec.evecs, spec.evals[:5], spec.mass)
    with pytest.raises(ShapeError, match=r"evals \[k\] and mass \[V\]"):
        Spectrum(spec.evecs, spec.evals[None], spec.mass)
    with pytest.raises(ShapeError, match=r"\[V, k\] or \[B, V, k\]"):
        Spectrum(spec.evecs[0], spec.evals, spec.mass)
    with pytest.raises(ShapeError, match="different batch sizes"):
        Spectrum(spec.evecs.expand(2, -1, -1), spec.evals.expand(3, -1), spec.mass.expand(2, -1))


def test_from_shape_tensors_reads_the_dicts_of_the_data_pipeline():
    rng = np.random.default_rng(0)
    v, k = 12, 6
    shape = SpectralShape(
        "blob",
        rng.normal(size=(v, 3)).astype(np.float32),
        np.zeros((0, 3), np.int64),
        np.full(v, 1.0 / v, np.float32),
        np.sort(rng.random(k)).astype(np.float32),
        rng.normal(size=(v, k)).astype(np.float32),
    )
    tensors = shape_tensors(shape, 4)
    spec = Spectrum.from_shape_tensors(tensors)
    assert spec.evecs is tensors["evecs"] and spec.evals is tensors["evals"]
    assert spec.mass is tensors["mass"]
    assert (spec.k, spec.n_verts) == (4, v)
    no_mass = {key: value for key, value in tensors.items() if key != "mass"}
    with pytest.raises(ShapeError, match="blob: the shape's tensors lack mass"):
        Spectrum.from_shape_tensors(no_mass)


def test_batched_spectra_lift_and_to():
    spec = _spectrum(10, 4)
    lifted = spec.lift(False)
    assert lifted.batched and lifted.evecs.shape == (1, 10, 4) and lifted.mass.shape == (1, 10)
    batch = Spectrum(*(torch.stack([t, t]) for t in (spec.evecs, spec.evals, spec.mass)))
    assert batch.batched and batch.lift(True) is batch and batch.truncate(2).evecs.shape[-1] == 2
    with pytest.raises(ShapeError, match="spec_x has a batch axis"):
        batch.lift(False, "spec_x")
    with pytest.raises(ShapeError, match="spec_y has no batch axis"):
        spec.lift(True, "spec_y")
    single = spec.to(torch.float32)
    assert all(t.dtype == torch.float32 for t in (single.evecs, single.evals, single.mass))
    assert spec.to("cpu").evecs.device.type == "cpu"


def test_project_is_phi_t_a_f():
    spec = _spectrum(15, 5)
    f = torch.randn(15, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    ref = spec.evecs.T @ torch.diag(spec.mass) @ f
    torch.testing.assert_close(spec.project(f), ref)
    assert torch.equal(spec.project(f), spectral_project(f, spec.evecs, spec.mass))
