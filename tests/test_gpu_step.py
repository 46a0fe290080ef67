"""A whole training step as a GPU runs it: no host syncs once warm, the same result as on CPU.

The CUDA tests are skipped without a GPU (the CI machines have none); on a GPU machine run
``python -m pytest -q tests/test_gpu_step.py`` (or ``bash benchmarks/gpu_check.sh``). The first
test runs everywhere: the same step on CPU, with the Sinkhorn kernels on their GPU path and a
guard that fails on any read of a tensor's value on the host.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hostreads import host_read_guard
from synthdata import deform, template_mesh

import rfmnet.fmap.sinkhorn.kernel as kernel
from rfmnet.backbones.diffusionnet import DiffusionNet
from rfmnet.fmap.modules import WaveletFmap
from rfmnet.fmap.spectrum import Spectrum
from rfmnet.geometry.preprocess import PreprocessConfig, preprocess_arrays
from rfmnet.geometry.sparse import to_torch_sparse
from rfmnet.losses.unsupervised import rfm_unsup_loss

needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")

K = 30


@pytest.fixture(scope="module")
def shapes() -> list[dict]:
    """Two preprocessed shapes (a template and a deformed copy), on CPU."""
    v0, f0 = template_mesh(3)
    rng = np.random.default_rng(0)
    out = []
    for i, v in enumerate([v0, deform(v0, rng)]):
        s = preprocess_arrays(v, f0, PreprocessConfig(k=K), name=f"s{i}")
        out.append(
            {
                "hks": torch.from_numpy(s.descriptor("hks")).float(),
                "mass": torch.from_numpy(s.mass).float(),
                "evals": torch.from_numpy(s.evals).float(),
                "evecs": torch.from_numpy(s.evecs).float(),
                "gradX": to_torch_sparse(s.gradX),
                "gradY": to_torch_sparse(s.gradY),
            }
        )
    return out


def _to(shapes: list[dict], device: str) -> list[dict]:
    """The batch on ``device``: new tensors every call, as Lightning copies every batch."""
    return [{k: v.to(device, copy=True) for k, v in s.items()} for s in shapes]


def _model(device: str, mode: str, dropout: float = 0.0):
    """The same initial network on every device (built on CPU from seed 0), its fmap, fused Adam
    (the optimizer of a GPU run: ``nonfinite_check=deferred``)."""
    torch.manual_seed(0)
    net = DiffusionNet(in_channels=16, out_channels=32, width=32, dropout=dropout).to(device)
    return net, WaveletFmap(mode=mode), torch.optim.Adam(net.parameters(), lr=1e-3, fused=True)


def _step(shapes, net, fmap, opt) -> torch.Tensor:
    sx, sy = shapes  # already on the model's device
    opt.zero_grad(set_to_none=True)
    fx = net(sx["hks"], **{k: v for k, v in sx.items() if k != "hks"})
    fy = net(sy["hks"], **{k: v for k, v in sy.items() if k != "hks"})
    spec_x, spec_y = Spectrum.from_shape_tensors(sx), Spectrum.from_shape_tensors(sy)
    out = fmap(fx, fy, spec_x, spec_y)
    loss = rfm_unsup_loss(out.P, spec_x.evecs, spec_y.evecs, out.C, p_evecs_y=out.P_evecs_y)
    loss.backward()
    opt.step()
    return loss.detach()


@pytest.mark.parametrize("mode", ["dense", "lean"])
def test_training_step_reads_nothing_on_the_host_on_the_gpu_path(shapes, monkeypatch, mode):
    """On CPU: the Sinkhorn kernels as on a GPU (log domain, no range checks), fused Adam,
    dropout on, a fresh copy of the batch every step; no tensor value is read on the host."""
    monkeypatch.setattr(kernel, "_sync_free", lambda device: True)
    guard = host_read_guard(monkeypatch)
    net, fmap, opt = _model("cpu", mode, dropout=0.5)
    _step(_to(shapes, "cpu"), net, fmap, opt)  # Adam's state is created here
    for _ in range(2):
        batch = _to(shapes, "cpu")
        guard["on"] = True
        try:
            loss = _step(batch, net, fmap, opt)
        finally:
            guard["on"] = False
        assert torch.isfinite(loss)


@needs_cuda
@pytest.mark.parametrize("mode", ["dense", "lean"])
def test_gpu_training_step_has_no_host_syncs(shapes, mode):
    """DiffusionNet (CSR gradient operators) + Sinkhorn + wavelet fmap + Eq. 7 + fused Adam.

    The first step allocates Adam's state. Every later step gets its batch copied to the device
    anew (as from a DataLoader), so it also converts the new operator tensors to CSR; it must
    queue all its work without waiting for the device.
    """
    net, fmap, opt = _model("cuda", mode)
    _step(_to(shapes, "cuda"), net, fmap, opt)
    losses = []
    for _ in range(2):
        batch = _to(shapes, "cuda")  # the copy is Lightning's, before the step
        torch.cuda.synchronize()
        torch.cuda.set_sync_debug_mode("error")
        try:
            losses.append(_step(batch, net, fmap, opt))
        finally:
            torch.cuda.set_sync_debug_mode("default")
    assert all(bool(torch.isfinite(v)) for v in losses)


@needs_cuda
def test_gpu_training_steps_match_cpu(shapes):
    """Three steps on CPU and on the GPU from the same weights give the same losses."""
    cpu, gpu = _model("cpu", "dense"), _model("cuda", "dense")
    on_gpu = _to(shapes, "cuda")
    got = [float(_step(on_gpu, *gpu)) for _ in range(3)]
    ref = [float(_step(shapes, *cpu)) for _ in range(3)]
    np.testing.assert_allclose(got, ref, rtol=1e-4)
