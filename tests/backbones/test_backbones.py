"""Tests for rfmnet.backbones: DiffusionNet, ResMLP and the registry."""

from __future__ import annotations

import numpy as np
import potpourri3d as pp3d
import pytest
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg
import torch
import trimesh
from scipy.spatial.transform import Rotation

from rfmnet.backbones import BACKBONES, DiffusionNet, ResMLP, build_backbone
from rfmnet.backbones.diffusionnet import (
    LearnedTimeDiffusion,
    SpatialGradientFeatures,
    _csr_pair,
    apply_operator,
    spectral_diffusion,
)
from rfmnet.backbones.dropout import FastDropout
from rfmnet.errors import ConfigError, ShapeError
from rfmnet.geometry.gradients import frames_and_gradients
from rfmnet.geometry.normalize import normalize
from rfmnet.geometry.sparse import to_torch_sparse

K = 24


def _bumpy(seed: int, subdiv: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """A non-symmetric bumpy ellipsoid (distinct eigenvalues), all with the same connectivity."""
    rng = np.random.default_rng(seed)
    m = trimesh.creation.icosphere(subdivisions=subdiv)
    v = np.asarray(m.vertices) * [1.0, 0.8, 0.6]
    d = rng.normal(size=(2, 3))
    v = v * (1.0 + 0.1 * np.sin(2.0 * v @ d[0]) + 0.05 * np.cos(3.0 * v @ d[1]))[:, None]
    f = np.asarray(m.faces, dtype=np.int64)
    return normalize(v, f)[0], f


def _operators(verts: np.ndarray, faces: np.ndarray, k: int = K) -> dict[str, torch.Tensor]:
    """Eigenpairs (test-local stand-in for the eigen module) and DiffusionNet operators, float64."""
    lap = pp3d.cotan_laplacian(verts, faces, denom_eps=1e-10)
    mass = pp3d.vertex_areas(verts, faces)
    mass += 1e-8 * mass.mean()
    shifted = lap + 1e-8 * scipy.sparse.eye(len(verts))
    if k >= len(verts) - 1:  # (almost) the full basis: dense solver
        evals, evecs = scipy.linalg.eigh(shifted.toarray(), np.diag(mass))
        evals, evecs = evals[:k], evecs[:, :k]
    else:
        a_mat = scipy.sparse.diags(mass)
        evals, evecs = scipy.sparse.linalg.eigsh(shifted, k=k, M=a_mat, sigma=1e-8)
    order = np.argsort(evals)
    evals, evecs = np.clip(evals[order], 0.0, None), evecs[:, order]
    _, gx, gy = frames_and_gradients(verts, faces)
    return {
        "mass": torch.from_numpy(mass),
        "evals": torch.from_numpy(evals),
        "evecs": torch.from_numpy(evecs),
        "gradX": to_torch_sparse(gx, dtype=torch.float64),
        "gradY": to_torch_sparse(gy, dtype=torch.float64),
    }


def _hks(ops: dict[str, torch.Tensor], n: int = 16) -> torch.Tensor:
    t = torch.logspace(-2, 0, n, dtype=torch.float64)
    return ops["evecs"] ** 2 @ torch.exp(-ops["evals"][:, None] * t)  # [V, n]


def _net(**kw) -> DiffusionNet:
    torch.manual_seed(0)
    net = DiffusionNet(16, out_channels=8, width=16, n_blocks=2, mlp_hidden=(16,), **kw).double()
    with torch.no_grad():  # non-trivial diffusion times
        for block in net.blocks:
            block.diffusion.diffusion_time.uniform_(1e-3, 0.1)
    return net


@pytest.fixture(scope="module")
def shapes() -> list[tuple[np.ndarray, np.ndarray, dict[str, torch.Tensor]]]:
    out = []
    for seed in (0, 1):
        v, f = _bumpy(seed)
        out.append((v, f, _operators(v, f)))
    return out


# ----------------------------------------------------------------------------------------------
# functional core
# ----------------------------------------------------------------------------------------------


def test_spectral_diffusion_identities(shapes) -> None:
    v, f, _ = shapes[0]
    ops = _operators(v, f, k=len(v))  # the full basis
    x = ops["evecs"][:, :3] @ torch.randn(3, 4, dtype=torch.float64)  # in the span
    tiny = torch.full((4,), 1e-12, dtype=torch.float64)
    out = spectral_diffusion(x, ops["mass"], ops["evals"], ops["evecs"], tiny)
    torch.testing.assert_close(out, x, atol=1e-8, rtol=1e-8)
    # an eigenvector decays by exp(-lambda t) for every channel's own t
    phi = ops["evecs"][:, 5:6].repeat(1, 3)
    t = torch.tensor([0.0, 0.1, 1.0], dtype=torch.float64)
    out = spectral_diffusion(phi, ops["mass"], ops["evals"], ops["evecs"], t)
    torch.testing.assert_close(out, phi * torch.exp(-ops["evals"][5] * t), atol=1e-8, rtol=1e-8)


def test_learned_time_diffusion_gradcheck() -> None:
    torch.manual_seed(0)
    v, k, c = 7, 4, 3
    x = torch.randn(v, c, dtype=torch.float64, requires_grad=True)
    mass = (torch.rand(v, dtype=torch.float64) + 0.5).requires_grad_()
    evals = (torch.rand(k, dtype=torch.float64) * 5).requires_grad_()
    evecs = torch.randn(v, k, dtype=torch.float64, requires_grad=True)
    times = (torch.rand(c, dtype=torch.float64) + 0.1).requires_grad_()
    assert torch.autograd.gradcheck(spectral_diffusion, (x, mass, evals, evecs, times))
    module = LearnedTimeDiffusion(c).double()
    with torch.no_grad():
        module.diffusion_time.copy_(torch.tensor([0.05, 0.3, 1.2]))
    assert torch.autograd.gradcheck(lambda xx: module(xx, mass, evals, evecs), (x,))
    xb = torch.randn(2, v, c, dtype=torch.float64, requires_grad=True)
    massb = torch.rand(2, v, dtype=torch.float64) + 0.5
    evecsb = torch.randn(2, v, k, dtype=torch.float64)
    evalsb = torch.rand(2, k, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda xx: module(xx, massb, evalsb, evecsb), (xb,))


def test_diffusion_time_projection_keeps_gradient() -> None:
    module = LearnedTimeDiffusion(2)
    assert torch.all(module.diffusion_time == 0)
    x, mass = torch.randn(5, 2), torch.ones(5)
    evals, evecs = torch.tensor([0.0, 2.0]), torch.randn(5, 2)
    module(x, mass, evals, evecs).pow(2).sum().backward()
    assert torch.all(module.diffusion_time >= 1e-8)
    assert torch.all(module.diffusion_time.grad != 0)  # a functional clamp would give zero here
    with torch.no_grad():
        module.diffusion_time.fill_(-3.0)
    module(x, mass, evals, evecs)
    assert torch.all(module.diffusion_time == torch.tensor(1e-8))


@pytest.mark.parametrize("rotations", [True, False])
def test_gradient_features_invariant_to_frame_rotation(rotations: bool) -> None:
    torch.manual_seed(0)
    feat = SpatialGradientFeatures(6, with_gradient_rotations=rotations).double()
    g = torch.randn(2, 10, 6, 2, dtype=torch.float64)
    theta = torch.rand(2, 10, 1, dtype=torch.float64) * 6.3  # one angle per vertex
    c, s = torch.cos(theta), torch.sin(theta)
    rotated = torch.stack([c * g[..., 0] - s * g[..., 1], s * g[..., 0] + c * g[..., 1]], -1)
    torch.testing.assert_close(feat(rotated), feat(g))
    # a reflection of the frame (flipped normal) is not a symmetry of the rotating variant
    if rotations:
        with torch.no_grad():
            feat.A_im.weight.normal_()
        flipped = torch.stack([g[..., 0], -g[..., 1]], -1)
        assert (feat(flipped) - feat(g)).abs().max() > 1e-3


def test_apply_operator() -> None:
    rng = np.random.default_rng(0)
    mat = scipy.sparse.random(6, 6, density=0.4, random_state=rng, format="csr")
    dense = torch.from_numpy(mat.toarray())
    x = torch.randn(6, 3, dtype=torch.float64)
    for layout in ("coo", "csr"):
        t = to_torch_sparse(mat, dtype=torch.float64, layout=layout)
        torch.testing.assert_close(apply_operator(t, x), dense @ x)
    t = to_torch_sparse(mat, dtype=torch.float64)
    xb = torch.randn(2, 6, 3, dtype=torch.float64)
    expected = dense @ xb
    torch.testing.assert_close(apply_operator(t, xb), expected)  # one operator, whole batch
    torch.testing.assert_close(apply_operator([t, t], xb), expected)
    torch.testing.assert_close(apply_operator(torch.stack([t, t]), xb), expected)
    with pytest.raises(ShapeError, match="one"):
        apply_operator([t], xb)


@pytest.mark.parametrize("layout", ["coo", "csr"])
def test_sparse_operator_product_gradients_and_conversion_cache(layout) -> None:
    # The CSR product (forward) and its transpose (backward) are the exact operator products,
    # the CSR pair is converted once per operator tensor, and an in-place edit invalidates it.
    rng = np.random.default_rng(1)
    mat = scipy.sparse.random(9, 9, density=0.3, random_state=rng, format="csr")
    op = to_torch_sparse(mat, dtype=torch.float64, layout=layout)
    dense = torch.from_numpy(mat.toarray())
    x = torch.randn(9, 4, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda v: apply_operator(op, v), (x,))
    g = torch.randn(9, 4, dtype=torch.float64)
    (gx,) = torch.autograd.grad(apply_operator(op, x), x, g)
    torch.testing.assert_close(gx, dense.T @ g)
    first = op._rfmnet_csr
    apply_operator(op, x)
    assert op._rfmnet_csr is first  # converted once
    if layout == "coo":
        op.values().mul_(2.0)  # an edited operator is converted again
        torch.testing.assert_close(apply_operator(op, x), 2.0 * dense @ x)
        assert op._rfmnet_csr is not first
        learned = op.detach().clone().requires_grad_()  # a learned operator keeps its gradient
        apply_operator(learned, x).sum().backward()
        assert learned.grad is not None and not hasattr(learned, "_rfmnet_csr")


def test_operator_conversion_does_not_coalesce_a_coalesced_operator(monkeypatch) -> None:
    # On a GPU every step converts the operators it was sent: coalesce() would read the number
    # of distinct entries on the host. A flagged operator (to_torch_sparse's) never calls it; an
    # unflagged one still converts correctly.
    rng = np.random.default_rng(2)
    mat = scipy.sparse.random(40, 30, density=0.2, random_state=rng, format="csr")
    dense = torch.from_numpy(mat.toarray())
    op = to_torch_sparse(mat, dtype=torch.float64)
    assert op.is_coalesced()
    unflagged = torch.sparse_coo_tensor(op.indices(), op.values(), op.shape)

    def no_coalesce(t):
        raise AssertionError("coalesce() called")

    monkeypatch.setattr(torch.Tensor, "coalesce", no_coalesce)
    csr, csr_t = _csr_pair(op)
    torch.testing.assert_close(csr.to_dense(), dense, rtol=0, atol=0)
    torch.testing.assert_close(csr_t.to_dense(), dense.T, rtol=0, atol=0)
    monkeypatch.undo()
    csr, csr_t = _csr_pair(unflagged)
    torch.testing.assert_close(csr_t.to_dense(), dense.T, rtol=0, atol=0)


# ----------------------------------------------------------------------------------------------
# DiffusionNet
# ----------------------------------------------------------------------------------------------


def test_diffusionnet_shapes_and_defaults(shapes) -> None:
    _, _, ops = shapes[0]
    net = DiffusionNet(16)
    assert len(net.blocks) == 4 and net.out_channels == 256
    assert net.first_linear.out_features == 128
    mlp = [m for m in net.blocks[0].mlp if isinstance(m, torch.nn.Linear)]
    assert [m.out_features for m in mlp] == [128, 128, 128]
    assert mlp[0].in_features == 3 * 128  # x, diffused x, gradient features
    assert sum(isinstance(m, FastDropout) and m.p == 0.5 for m in net.blocks[0].mlp) == 2
    assert net.required_fields == ("mass", "evals", "evecs", "gradX", "gradY")
    ops32 = {k: v.float() for k, v in ops.items()}
    x = _hks(ops).float()
    assert net(x, **ops32).shape == (len(x), 256)
    assert net(x[None].repeat(3, 1, 1), **ops32).shape == (3, len(x), 256)
    plain = DiffusionNet(16, with_gradient_features=False)
    assert plain.required_fields == ("mass", "evals", "evecs")
    assert DiffusionNet.required_fields == ("mass", "evals", "evecs", "gradX", "gradY")
    out = plain(x, ops32["mass"], ops32["evals"], ops32["evecs"], shot=None)
    assert out.shape == (len(x), 256)


def test_diffusionnet_batched_equals_unbatched(shapes) -> None:
    net = _net().eval()
    singles, xs = [], []
    for _, _, ops in shapes:
        x = _hks(ops)
        xs.append(x)
        singles.append(net(x, **ops))
    stack = {k: torch.stack([s[2][k] for s in shapes]) for k in ("mass", "evals", "evecs")}
    x = torch.stack(xs)
    for grads in ("list", "tuple", "stacked"):
        gx = [s[2]["gradX"] for s in shapes]
        gy = [s[2]["gradY"] for s in shapes]
        if grads == "tuple":
            gx, gy = tuple(gx), tuple(gy)
        elif grads == "stacked":
            gx, gy = torch.stack(gx), torch.stack(gy)
        out = net(x, gradX=gx, gradY=gy, **stack)
        torch.testing.assert_close(out, torch.stack(singles), atol=1e-10, rtol=1e-10)
    assert (singles[0] - singles[1]).abs().max() > 1e-4  # the two shapes really differ


def test_diffusionnet_gradients_reach_all_parameters(shapes) -> None:
    _, _, ops = shapes[0]
    net = _net(dropout=0.5).train()
    with torch.no_grad():
        for block in net.blocks:
            block.diffusion.diffusion_time.zero_()  # the initial state: times at 0
    net(_hks(ops), **ops).pow(2).mean().backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    assert all(torch.all(b.diffusion.diffusion_time.grad != 0) for b in net.blocks)


@pytest.mark.parametrize("seed", [0, 1])
def test_diffusionnet_rotation_invariant(shapes, seed: int) -> None:
    v, f, ops = shapes[seed]
    rot = Rotation.from_rotvec([0.9, -0.4, 2.1] if seed else [-1.5, 0.3, 0.2]).as_matrix()
    ops_rot = _operators(v @ rot.T, f)  # everything recomputed from the rotated mesh
    net = _net().eval()
    with torch.no_grad():
        out, out_rot = net(_hks(ops), **ops), net(_hks(ops_rot), **ops_rot)
    torch.testing.assert_close(out_rot, out, atol=1e-9 * float(out.abs().max()), rtol=1e-8)
    # the gradient features matter: zero operators change the output
    zero = torch.zeros(len(v), len(v), dtype=torch.float64).to_sparse()
    with torch.no_grad():
        no_grad_feats = net(_hks(ops), **{**ops, "gradX": zero, "gradY": zero})
    assert (no_grad_feats - out).abs().max() > 1e-3


def test_diffusionnet_errors(shapes) -> None:
    _, _, ops = shapes[0]
    net = _net()
    x = _hks(ops)
    with pytest.raises(ShapeError, match="gradX"):
        net(x, ops["mass"], ops["evals"], ops["evecs"])
    with pytest.raises(ShapeError, match=r"\[V, 16\]"):
        net(x[:, :5], **ops)
    with pytest.raises(ShapeError, match="evecs"):
        net(x[:-1], **ops)
    with pytest.raises(ConfigError, match="spectral"):
        DiffusionNet(16, diffusion_method="implicit_dense")
    with pytest.raises(ConfigError, match="last_activation"):
        DiffusionNet(16, last_activation="gelu6")
    sm = DiffusionNet(16, out_channels=5, width=8, n_blocks=1, last_activation="softmax").double()
    torch.testing.assert_close(sm(x, **ops).sum(-1), torch.ones(len(x), dtype=torch.float64))


# ----------------------------------------------------------------------------------------------
# ResMLP and the registry
# ----------------------------------------------------------------------------------------------


def test_resmlp_structure_and_shapes() -> None:
    torch.manual_seed(0)
    net = ResMLP(out_channels=32, width=64, dropout=0.1)
    assert len(net.blocks) == 7 and net.in_channels == 352
    assert net.required_fields == ()  # SHOT is its input x, no other field
    x = torch.randn(2, 50, 352)
    assert net(x).shape == (2, 50, 32)
    assert net(x[0], mass=torch.ones(50), evals=None, gradX=None).shape == (50, 32)
    with pytest.raises(ShapeError, match="SHOT"):
        net(torch.randn(50, 351))
    # BatchNorm over vertices: in training mode a batch is normalized like its flattened rows
    net.train()
    torch.manual_seed(1)
    a = net(x)
    torch.manual_seed(1)
    b = net(x.reshape(100, 352)).reshape(2, 50, 32)
    torch.testing.assert_close(a, b)
    a.pow(2).mean().backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    net.eval()
    torch.testing.assert_close(net(x), torch.stack([net(x[0]), net(x[1])]))


def test_resmlp_block_is_residual() -> None:
    net = ResMLP(in_channels=4, out_channels=4, width=4, n_blocks=1).eval()
    block = net.blocks[0]
    with torch.no_grad():
        block.bn2.weight.zero_()
        block.bn2.bias.zero_()
    h = torch.randn(10, 4)
    torch.testing.assert_close(block(h), torch.relu(h))  # the second branch is off


def test_build_backbone() -> None:
    assert set(BACKBONES) == {"diffusionnet", "resmlp"}
    net = build_backbone("DiffusionNet", in_channels=16, width=8, n_blocks=1)
    assert isinstance(net, DiffusionNet) and net.first_linear.out_features == 8
    assert isinstance(build_backbone("resmlp", width=8, n_blocks=2), ResMLP)
    with pytest.raises(ConfigError, match=r"diffusionnet.*resmlp"):
        build_backbone("pointnet")
    with pytest.raises(ConfigError, match="widht"):
        build_backbone("resmlp", widht=8)
    with pytest.raises(ConfigError, match="in_channels"):
        build_backbone("diffusionnet")
