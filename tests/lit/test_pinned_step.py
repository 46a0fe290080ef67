"""A training step's loss and gradients, pinned to values recorded from the code before the
per-shape ``Spectrum`` refactor (issue 16): a change of plumbing must not change the numbers.

The pair is synthetic (random features, mass-orthonormal random bases, ring-graph gradient
operators) so that the values depend only on the model code, not on the data pipeline.
"""

from __future__ import annotations

import pytest
import torch

from rfmnet.geometry.descriptors import DESCRIPTOR_DIMS
from rfmnet.lit.module import RFMNetModule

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


if __name__ == "__main__":  # print the values to record
    for name in sorted(CASES):
        print(name, tuple(repr(x) for x in _step(name)))
