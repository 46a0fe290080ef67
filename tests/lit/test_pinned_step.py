"""A training step: its loss and gradients pinned to recorded values, and the step as a GPU runs
it (no host syncs once warm, the same losses as on CPU).

The pinned values were recorded from the code before the per-shape ``Spectrum`` refactor (issue
16): a change of plumbing must not change the numbers. Their pair is synthetic (random features,
mass-orthonormal random bases, ring-graph gradient operators) so that the values depend only on
the model code, not on the data pipeline.

The GPU step (DiffusionNet with CSR gradient operators, Sinkhorn, wavelet fmap, Eq. 7, fused
Adam) runs on every ``device``; its CUDA cases (marker ``gpu``) are skipped without a GPU, and
``python -m pytest -q -m gpu tests`` (or ``bash benchmarks/gpu_check.sh``) runs them on one. On
CPU, a test runs the same step with the Sinkhorn kernels on their GPU path under a guard that
fails on any read of a tensor's value on the host.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hostreads import host_read_guard, no_host_syncs
from synthdata import deform, template_mesh

import rfmnet.fmap.sinkhorn.kernel as kernel
from rfmnet.backbones.diffusionnet import DiffusionNet
from rfmnet.fmap.modules import WaveletFmap
from rfmnet.fmap.spectrum import Spectrum
from rfmnet.geometry.descriptors import DESCRIPTOR_DIMS
from rfmnet.geometry.preprocess import PreprocessConfig, preprocess_arrays
from rfmnet.geometry.sparse import to_torch_sparse
from rfmnet.lit.module import RFMNetModule
from rfmnet.losses.unsupervised import rfm_unsup_loss

DIFFUSIONNET = {  # conf/backbone/diffusionnet.yaml
    "name": "diffusionnet",
    "input_features": "hks",
    "out_channels": 256,
    "width": 128,
    "n_blocks": 4,
    "mlp_hidden": [128, 128],
    "dropout": 0.5,
    "with_gradient_features": True,
    "with_gradient_rotations": True,
}
WAVELET = {"name": "wavelet", "sigma": 0.1, "n_iter": 10, "n_scales": 5, "include_scaling": True}
UNSUP = {"name": "unsup", "w_orth": 0.0, "w_bij": 0.0, "w_lap": 0.0, "w_desc": 0.0}
PENALTIES = {"name": "unsup", "w_orth": 0.1, "w_bij": 0.2, "w_lap": 0.3, "w_desc": 0.4}

CASES = {  # name: (fmap, loss, module options)
    "default": (WAVELET, UNSUP, {"k": 16}),
    "penalties": ({**WAVELET, "mode": "lean"}, PENALTIES, {"k": 12}),
    "lstsq_sup": ({"name": "lstsq", "lambda_reg": 0.01}, {"name": "fmap_sup"}, {"k": 12}),
    "partial": ({"name": "ot", "sigma": 0.1, "n_iter": 10}, UNSUP, {"k": 12, "partial": True}),
}

# (loss, gradient L2 norm, ||C||_F), recorded from the code before the refactor (commit 2973f0a).
RECORDED = {
    "default": (1.015102505683899, 0.7129429856243797, 0.9571127781221397),
    "penalties": (7.690051555633545, 6.2430213689988, 0.7076707936218204),
    "lstsq_sup": (7.468133449554443, 13.989014315583391, 1.9510074703556561),
    "partial": (0.9119680523872375, 1.0108908399188874, 1.487967501366554),
}


def _ring_gradient(v: int, g: torch.Generator) -> torch.Tensor:
    """A sparse ``[V, V]`` weighted difference operator on a ring (stands in for gradX/gradY)."""
    i = torch.arange(v)
    rows = torch.cat([i, i])
    cols = torch.cat([(i + 1) % v, (i - 1) % v])
    w = torch.rand(v, generator=g) + 0.5
    vals = torch.cat([w, -w])
    return torch.sparse_coo_tensor(
        torch.stack([rows, cols]), vals, (v, v), check_invariants=False
    ).coalesce()


def _shape(v: int, k: int, seed: int, n_corres: int = 30) -> dict:
    """One synthetic shape's tensors, as ``rfmnet.data.pairs.shape_tensors`` makes them."""
    g = torch.Generator().manual_seed(seed)
    mass = torch.rand(v, generator=g, dtype=torch.float64) / v + 0.5 / v
    q = torch.linalg.qr(torch.randn(v, k, generator=g, dtype=torch.float64))[0]
    evecs = q / mass.sqrt().unsqueeze(-1)  # Phi^T A Phi = I
    evals = torch.cat([torch.zeros(1), torch.rand(k - 1, generator=g).sort().values * 50])
    return {
        "name": f"s{seed}",
        "feat": torch.randn(v, DESCRIPTOR_DIMS["hks"], generator=g),
        "mass": mass.float(),
        "evals": evals.float(),
        "evecs": evecs.float(),
        "gradX": _ring_gradient(v, g),
        "gradY": _ring_gradient(v, g),
        "corres": torch.randperm(v, generator=g)[:n_corres],
    }


def _step(case: str) -> tuple[float, float, float]:
    """Loss, gradient norm and ``||C||_F`` of one training step of a fresh seeded model."""
    fmap, loss, options = CASES[case]
    torch.manual_seed(0)
    model = RFMNetModule(DIFFUSIONNET, fmap, loss, **options)
    batch = {"x": _shape(48, 20, 1), "y": _shape(56, 20, 2)}
    torch.manual_seed(1)  # the dropout masks
    out, fx, fy, spec_x, spec_y = model(batch)
    value, _ = model.compute_loss(batch, out, fx, fy, spec_x, spec_y)
    value.backward()
    sq = sum(p.grad.double().square().sum() for p in model.parameters() if p.grad is not None)
    return float(value.detach()), float(sq.sqrt()), float(out.C.detach().double().norm())


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_training_step_gives_the_recorded_loss_and_gradients(case):
    got = _step(case)
    torch.testing.assert_close(
        torch.tensor(got, dtype=torch.float64),
        torch.tensor(RECORDED[case], dtype=torch.float64),
        rtol=1e-6,
        atol=0.0,
    )


# --------------------------------------------------------------- the step as a GPU runs it
MESH_K = 30


@pytest.fixture(scope="module")
def mesh_pair() -> list[dict]:
    """Two preprocessed shapes (a template and a deformed copy), on CPU."""
    v0, f0 = template_mesh(3)
    rng = np.random.default_rng(0)
    out = []
    for i, v in enumerate([v0, deform(v0, rng)]):
        s = preprocess_arrays(v, f0, PreprocessConfig(k=MESH_K), name=f"s{i}")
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


def _copy_to(shapes: list[dict], device) -> list[dict]:
    """The batch on ``device``: new tensors every call, as Lightning copies every batch."""
    return [{k: v.to(device, copy=True) for k, v in s.items()} for s in shapes]


def _gpu_model(device, mode: str, dropout: float = 0.0):
    """The same initial network on every device (built on CPU from seed 0), its fmap, fused Adam
    (the optimizer of a GPU run: ``nonfinite_check=deferred``)."""
    torch.manual_seed(0)
    net = DiffusionNet(in_channels=16, out_channels=32, width=32, dropout=dropout).to(device)
    return net, WaveletFmap(mode=mode), torch.optim.Adam(net.parameters(), lr=1e-3, fused=True)


def _gpu_step(shapes, net, fmap, opt) -> torch.Tensor:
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
def test_training_step_reads_nothing_on_the_host_on_the_gpu_path(mesh_pair, monkeypatch, mode):
    """On CPU: the Sinkhorn kernels as on a GPU (log domain, no range checks), fused Adam,
    dropout on, a fresh copy of the batch every step; no tensor value is read on the host."""
    monkeypatch.setattr(kernel, "_sync_free", lambda device: True)
    guard = host_read_guard(monkeypatch)
    net, fmap, opt = _gpu_model("cpu", mode, dropout=0.5)
    _gpu_step(_copy_to(mesh_pair, "cpu"), net, fmap, opt)  # Adam's state is created here
    for _ in range(2):
        batch = _copy_to(mesh_pair, "cpu")
        guard["on"] = True
        try:
            loss = _gpu_step(batch, net, fmap, opt)
        finally:
            guard["on"] = False
        assert torch.isfinite(loss)


@pytest.mark.parametrize("mode", ["dense", "lean"])
def test_training_step_on_device_has_no_host_syncs(mesh_pair, device, mode):
    """DiffusionNet (CSR gradient operators) + Sinkhorn + wavelet fmap + Eq. 7 + fused Adam.

    The first step allocates Adam's state. Every later step gets its batch copied to the device
    anew (as from a DataLoader), so it also converts the new operator tensors to CSR; on a GPU
    it must queue all its work without waiting for the device (on CPU: nothing to wait for).
    """
    net, fmap, opt = _gpu_model(device, mode)
    _gpu_step(_copy_to(mesh_pair, device), net, fmap, opt)
    losses = []
    for _ in range(2):
        batch = _copy_to(mesh_pair, device)  # the copy is Lightning's, before the step
        with no_host_syncs(device):
            losses.append(_gpu_step(batch, net, fmap, opt))
    assert all(bool(torch.isfinite(v)) for v in losses)


def test_training_steps_on_device_match_cpu(mesh_pair, device):
    """Three steps on CPU and on the device from the same weights give the same losses."""
    cpu, dev = _gpu_model("cpu", "dense"), _gpu_model(device, "dense")
    on_dev = _copy_to(mesh_pair, device)
    got = [float(_gpu_step(on_dev, *dev)) for _ in range(3)]
    ref = [float(_gpu_step(mesh_pair, *cpu)) for _ in range(3)]
    np.testing.assert_allclose(got, ref, rtol=1e-4)


if __name__ == "__main__":  # print the values to record
    for name in sorted(CASES):
        print(name, tuple(repr(x) for x in _step(name)))
