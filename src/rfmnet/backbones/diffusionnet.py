"""DiffusionNet (Sharp, Attaiki, Crane, Ovsjanikov 2022): a discretization-agnostic surface network.

Each block diffuses its input features with learned per-channel times (spectral acceleration:
``x -> Φ exp(-λ t) Φᵀ A x``), forms rotation-invariant features from the diffused features'
tangent-plane gradients, concatenates ``[x, diffused, gradient features]``, applies a per-vertex
MLP and adds the block input back (residual).

Notation (shapes in docstrings):
    ``V`` vertices, ``C`` channels, ``K`` eigenpairs, ``B`` batch size.
    ``mass [V]`` lumped vertex areas (the diagonal of ``A``), ``evals [K]`` Laplacian eigenvalues,
    ``evecs [V, K]`` eigenvectors with ``Φᵀ A Φ = I``, ``gradX``/``gradY`` sparse ``[V, V]``
    operators from :func:`rfmnet.geometry.gradients.gradient_operators`.

Contract: torch in, torch out. Every tensor argument may carry a leading batch dimension
(``x [B, V, C]``, ``mass [B, V]``, ``evals [B, K]``, ``evecs [B, V, K]``); the gradient operators
are then a list/tuple of ``B`` sparse ``[V, V]`` tensors (or one ``[V, V]`` tensor shared by the
whole batch, or a sparse COO ``[B, V, V]``). Unbatched and batched calls give the same result.
Padding a batch to a common ``V`` is safe when padded vertices have zero mass, zero
eigenvector rows and zero operator rows/columns.

:func:`rfmnet.geometry.sparse.to_torch_sparse` converts the scipy CSR operators to torch sparse
tensors.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence

import torch
from torch import nn
from torch.autograd.function import once_differentiable

from rfmnet.backbones.dropout import FastDropout
from rfmnet.backbones.registry import BACKBONES
from rfmnet.errors import ConfigError, ShapeError

__all__ = [
    "DiffusionNet",
    "DiffusionNetBlock",
    "LearnedTimeDiffusion",
    "MiniMLP",
    "SpatialGradientFeatures",
    "apply_operator",
    "spectral_diffusion",
]

MIN_DIFFUSION_TIME = 1e-8
"""Diffusion times are projected to ``>= 1e-8`` before every forward pass (DiffusionNet)."""

SparseOps = torch.Tensor | Sequence[torch.Tensor]


# ----------------------------------------------------------------------------------------------
# functional core
# ----------------------------------------------------------------------------------------------


def spectral_diffusion(
    x: torch.Tensor,
    mass: torch.Tensor,
    evals: torch.Tensor,
    evecs: torch.Tensor,
    times: torch.Tensor,
) -> torch.Tensor:
    """Heat diffusion of every channel for its own time, in a truncated eigenbasis.

    ``out = Φ diag(exp(-λ t_c)) Φᵀ A x_c`` for every channel ``c``.

    Args:
        x: ``[V, C]`` or ``[B, V, C]`` features.
        mass: ``[V]`` or ``[B, V]`` lumped vertex areas.
        evals: ``[K]`` or ``[B, K]``.
        evecs: ``[V, K]`` or ``[B, V, K]``, A-orthonormal.
        times: ``[C]`` non-negative diffusion times.

    Returns:
        ``[V, C]`` or ``[B, V, C]`` diffused features.
    """
    x_spec = evecs.transpose(-2, -1) @ (x * mass.unsqueeze(-1))  # [B, K, C]
    coefs = torch.exp(-evals.unsqueeze(-1) * times)  # [B, K, C]
    return evecs @ (coefs * x_spec)  # [B, V, C]


class _FixedSparseMM(torch.autograd.Function):
    """``op @ x`` for a constant sparse operator, given as CSR and with its transpose as CSR.

    torch's own product with a COO operator, and its backward (which transposes and re-sorts the
    operator every time), took 6.4 ms for a 5K-vertex gradient operator and 128 channels on 2
    CPU cores; the two CSR products take 1.5 ms.
    """

    @staticmethod
    def forward(ctx, x: torch.Tensor, csr: torch.Tensor, csr_t: torch.Tensor) -> torch.Tensor:
        ctx.csr_t = csr_t
        return csr @ x

    @staticmethod
    @once_differentiable
    def backward(ctx, grad: torch.Tensor):
        return ctx.csr_t @ grad, None, None


def _csr_pair(op: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(op, op^T)`` as CSR, converted once per operator tensor (kept on the tensor itself, so
    it lives exactly as long as the operator; recomputed if the operator was edited in place).

    On a GPU a training step gets new operator tensors every step (the batch is copied to the
    device), so the conversion runs inside the step there and must not wait for the device: the
    transpose is ordered by a sort of known size instead of ``coalesce()``, whose output size
    (the number of distinct entries) would be read on the host. The operators of
    :func:`rfmnet.geometry.sparse.to_torch_sparse` are flagged coalesced, and the flag survives
    ``.to(device)``.
    """
    cached = getattr(op, "_rfmnet_csr", None)
    if cached is not None and cached[0] == op._version:
        return cached[1], cached[2]
    with warnings.catch_warnings():  # torch's "CSR support is in beta" notice
        warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta")
        coo = op if op.layout == torch.sparse_coo else op.to_sparse_coo()
        if not coo.is_coalesced():  # may read a device value on the host: only unflagged input
            coo = coo.coalesce()
        (rows, cols), vals = coo.indices(), coo.values()
        n_rows, n_cols = coo.shape
        order = torch.argsort(cols * n_rows + rows)  # column-major order: distinct keys
        t_indices = torch.stack([cols[order], rows[order]])
        coo_t = torch.sparse_coo_tensor(  # valid by construction: checking would read it back
            t_indices, vals[order], (n_cols, n_rows), is_coalesced=True, check_invariants=False
        )
        pair = (coo.to_sparse_csr(), coo_t.to_sparse_csr())
    op._rfmnet_csr = (op._version, *pair)
    return pair


def _apply_one(op: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``op [V, V] @ x [V, C]`` for a sparse (any layout) or dense ``op``."""
    if op.layout == torch.strided:
        return op @ x
    if op.requires_grad:  # a learned operator: torch's own product, with its gradient
        return torch.sparse.mm(op, x)
    csr, csr_t = _csr_pair(op)
    return _FixedSparseMM.apply(x, csr, csr_t)


def apply_operator(op: SparseOps, x: torch.Tensor) -> torch.Tensor:
    """Apply a per-shape ``[V, V]`` operator to features, batched or not.

    Args:
        op: sparse or dense ``[V, V]`` (shared by the whole batch), a list/tuple of ``B`` of them,
            or a sparse COO / dense ``[B, V, V]`` tensor.
        x: ``[V, C]`` or ``[B, V, C]``.

    Returns:
        Same shape as ``x``.
    """
    if isinstance(op, (list, tuple)):
        if x.dim() != 3 or len(op) != x.shape[0]:
            raise ShapeError(
                f"got {len(op)} gradient operators for features of shape {tuple(x.shape)}; "
                "pass one [V, V] operator per batch element"
            )
        return torch.stack([_apply_one(o, xb) for o, xb in zip(op, x, strict=True)])
    if op.dim() == 3:
        if x.dim() != 3:
            raise ShapeError(f"batched operator {tuple(op.shape)} with unbatched x {x.shape}")
        return torch.bmm(op, x)
    if x.dim() == 2:
        return _apply_one(op, x)
    b, v, c = x.shape  # one operator for the whole batch: a single [V, V] x [V, B*C] product
    y = _apply_one(op, x.transpose(0, 1).reshape(v, b * c))
    return y.reshape(v, b, c).transpose(0, 1)


# ----------------------------------------------------------------------------------------------
# modules
# ----------------------------------------------------------------------------------------------


class LearnedTimeDiffusion(nn.Module):
    """Per-channel heat diffusion with learned times (spectral method).

    Times start at 0 and are projected onto ``t >= 1e-8`` in place before each forward pass
    (projected gradient descent, as in DiffusionNet). A functional ``clamp`` would be wrong here:
    its gradient is zero below the bound, so times initialized at 0 would never move.

    Args:
        channels: number of channels ``C``.
        method: only ``"spectral"`` (the forward pass has no Laplacian for the implicit method).
    """

    def __init__(self, channels: int, method: str = "spectral") -> None:
        super().__init__()
        if method != "spectral":
            raise ConfigError(
                f"diffusion_method={method!r} is not supported; use diffusion_method='spectral'"
            )
        self.channels = int(channels)
        self.method = method
        self.diffusion_time = nn.Parameter(torch.zeros(self.channels))

    def forward(
        self, x: torch.Tensor, mass: torch.Tensor, evals: torch.Tensor, evecs: torch.Tensor
    ) -> torch.Tensor:
        """Diffuse ``x``.

        Args:
            x: ``[V, C]`` or ``[B, V, C]``.
            mass: ``[V]`` or ``[B, V]``.
            evals: ``[K]`` or ``[B, K]``.
            evecs: ``[V, K]`` or ``[B, V, K]``.

        Returns:
            ``[V, C]`` or ``[B, V, C]``.
        """
        if x.shape[-1] != self.channels:
            raise ShapeError(f"expected {self.channels} channels, got x of shape {tuple(x.shape)}")
        with torch.no_grad():
            self.diffusion_time.clamp_(min=MIN_DIFFUSION_TIME)
        return spectral_diffusion(x, mass, evals, evecs, self.diffusion_time)


class SpatialGradientFeatures(nn.Module):
    """Rotation-invariant features from per-channel tangent gradients.

    Treating each channel's gradient ``g = (g_x, g_y)`` as a complex number, a learned
    complex-linear map mixes channels, ``h = (A_re + i A_im) g`` (or a real ``A`` without
    rotations), and the feature is ``tanh(Re(conj(g) h)) = tanh(g_x h_x + g_y h_y)``. A rotation of
    the tangent frame multiplies every ``g`` at a vertex by the same unit complex number, which
    cancels in ``conj(g) h``: the features do not depend on the choice of ``basis_x``.

    Args:
        channels: ``C``.
        with_gradient_rotations: complex (rotating) rather than real channel mixing.
    """

    def __init__(self, channels: int, with_gradient_rotations: bool = True) -> None:
        super().__init__()
        self.with_gradient_rotations = bool(with_gradient_rotations)
        if self.with_gradient_rotations:
            self.A_re = nn.Linear(channels, channels, bias=False)
            self.A_im = nn.Linear(channels, channels, bias=False)
        else:
            self.A = nn.Linear(channels, channels, bias=False)

    def forward(self, grads: torch.Tensor) -> torch.Tensor:
        """Compute the features.

        Args:
            grads: ``[..., V, C, 2]`` gradient components along ``(basis_x, basis_y)``.

        Returns:
            ``[..., V, C]``.
        """
        return self.from_components(grads[..., 0], grads[..., 1])

    def from_components(self, gx: torch.Tensor, gy: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` from the two components ``[..., V, C]`` as separate tensors.

        Contiguous components spare the linear layers a copy of each strided slice of a
        ``[..., V, C, 2]`` stack (forward and backward).
        """
        if self.with_gradient_rotations:
            hx = self.A_re(gx) - self.A_im(gy)
            hy = self.A_re(gy) + self.A_im(gx)
        else:
            hx, hy = self.A(gx), self.A(gy)
        return torch.tanh(gx * hx + gy * hy)


class MiniMLP(nn.Sequential):
    """Per-vertex MLP: ``Linear`` layers with ReLU between them, dropout before all but the first.

    Args:
        sizes: layer widths ``[in, hidden..., out]``.
        dropout: dropout probability (``0`` disables it).
    """

    def __init__(self, sizes: Sequence[int], dropout: float = 0.0) -> None:
        super().__init__()
        sizes = [int(s) for s in sizes]
        if len(sizes) < 2:
            raise ConfigError(f"an MLP needs at least an input and an output size, got {sizes}")
        for i in range(len(sizes) - 1):
            if dropout and i > 0:
                self.add_module(f"dropout_{i}", FastDropout(p=float(dropout)))
            self.add_module(f"linear_{i}", nn.Linear(sizes[i], sizes[i + 1]))
            if i + 2 < len(sizes):
                self.add_module(f"relu_{i}", nn.ReLU())


class DiffusionNetBlock(nn.Module):
    """Diffusion -> gradient features -> concat -> MLP -> residual.

    The MLP sees ``[x, x_diffused, grad_features]`` concatenated over channels.

    Args:
        width: channels ``C`` in and out.
        mlp_hidden: hidden sizes of the block's MLP.
        dropout: dropout probability inside the MLP.
        diffusion_method: ``"spectral"``.
        with_gradient_features: add the spatial gradient features.
        with_gradient_rotations: complex channel mixing in the gradient features.
    """

    def __init__(
        self,
        width: int,
        mlp_hidden: Sequence[int] = (128, 128),
        dropout: float = 0.5,
        diffusion_method: str = "spectral",
        with_gradient_features: bool = True,
        with_gradient_rotations: bool = True,
    ) -> None:
        super().__init__()
        self.width = int(width)
        self.with_gradient_features = bool(with_gradient_features)
        self.diffusion = LearnedTimeDiffusion(self.width, method=diffusion_method)
        mlp_in = 2 * self.width
        if self.with_gradient_features:
            self.gradient_features = SpatialGradientFeatures(self.width, with_gradient_rotations)
            mlp_in += self.width
        self.mlp = MiniMLP([mlp_in, *mlp_hidden, self.width], dropout=dropout)

    def forward(
        self,
        x: torch.Tensor,
        mass: torch.Tensor,
        evals: torch.Tensor,
        evecs: torch.Tensor,
        gradX: SparseOps | None = None,  # noqa: N803 (the field names of the shape)
        gradY: SparseOps | None = None,  # noqa: N803
    ) -> torch.Tensor:
        """Apply the block.

        Args:
            x: ``[V, C]`` or ``[B, V, C]``.
            mass: ``[V]`` or ``[B, V]``.
            evals: ``[K]`` or ``[B, K]``.
            evecs: ``[V, K]`` or ``[B, V, K]``.
            gradX: sparse ``[V, V]``, or ``B`` of them (see :func:`apply_operator`).
            gradY: like ``gradX``.

        Returns:
            ``[V, C]`` or ``[B, V, C]``.
        """
        x_diffuse = self.diffusion(x, mass, evals, evecs)
        parts = [x, x_diffuse]
        if self.with_gradient_features:
            gx, gy = apply_operator(gradX, x_diffuse), apply_operator(gradY, x_diffuse)
            parts.append(self.gradient_features.from_components(gx, gy))  # [B, V, C]
        return x + self.mlp(torch.cat(parts, dim=-1))


def _softmax(x: torch.Tensor) -> torch.Tensor:
    return torch.softmax(x, dim=-1)


def _log_softmax(x: torch.Tensor) -> torch.Tensor:
    return torch.log_softmax(x, dim=-1)


_ACTIVATIONS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "relu": torch.relu,
    "tanh": torch.tanh,
    "sigmoid": torch.sigmoid,
    "softmax": _softmax,
    "log_softmax": _log_softmax,
}


@BACKBONES.register("diffusionnet")
class DiffusionNet(nn.Module):
    """DiffusionNet: input linear, ``n_blocks`` DiffusionNet blocks, output linear.

    Defaults are the RFMNet training defaults (SPEC "Training defaults"): width 128, 4 blocks,
    MLP ``[128, 128]``, dropout 0.5, spectral diffusion with learned times, gradient features
    with rotations, 256 output channels.

    Args:
        in_channels: input feature channels (16 for HKS).
        out_channels: output feature channels.
        width: internal channels.
        n_blocks: number of blocks.
        mlp_hidden: hidden sizes of each block's MLP.
        dropout: dropout probability in the MLPs (``0`` disables it).
        with_gradient_features: use the spatial gradient features (then ``gradX``/``gradY`` are
            required inputs).
        with_gradient_rotations: complex channel mixing of the gradients.
        diffusion_method: ``"spectral"``.
        last_activation: ``None``, a callable, or one of ``"relu"``, ``"tanh"``, ``"sigmoid"``,
            ``"softmax"``, ``"log_softmax"`` (the last two over channels).

    Attributes:
        required_fields: the shape fields :meth:`forward` needs besides ``x``; an instance built
            with ``with_gradient_features=False`` drops ``gradX``/``gradY`` from it.
    """

    required_fields: tuple[str, ...] = ("mass", "evals", "evecs", "gradX", "gradY")

    def __init__(
        self,
        in_channels: int,
        out_channels: int = 256,
        width: int = 128,
        n_blocks: int = 4,
        mlp_hidden: Sequence[int] = (128, 128),
        dropout: float = 0.5,
        with_gradient_features: bool = True,
        with_gradient_rotations: bool = True,
        diffusion_method: str = "spectral",
        last_activation: str | Callable[[torch.Tensor], torch.Tensor] | None = None,
    ) -> None:
        super().__init__()
        for name, val in [("in_channels", in_channels), ("out_channels", out_channels)]:
            if int(val) < 1:
                raise ConfigError(f"{name} must be >= 1, got {val}")
        if int(width) < 1 or int(n_blocks) < 0:
            raise ConfigError(f"need width >= 1 and n_blocks >= 0, got {width} and {n_blocks}")
        if not 0.0 <= float(dropout) < 1.0:
            raise ConfigError(f"dropout must be in [0, 1), got {dropout}")
        if isinstance(last_activation, str):
            if last_activation not in _ACTIVATIONS:
                raise ConfigError(
                    f"unknown last_activation {last_activation!r}; "
                    f"choose one of {sorted(_ACTIVATIONS)} or None"
                )
            self._last_activation = _ACTIVATIONS[last_activation]
        else:
            self._last_activation = last_activation
        self.in_channels = int(in_channels)
        self.out_channels = int(out_channels)
        self.with_gradient_features = bool(with_gradient_features)
        if not self.with_gradient_features:
            self.required_fields = ("mass", "evals", "evecs")
        self.first_linear = nn.Linear(self.in_channels, int(width))
        self.blocks = nn.ModuleList(
            DiffusionNetBlock(
                int(width),
                mlp_hidden=[int(h) for h in mlp_hidden],
                dropout=float(dropout),
                diffusion_method=diffusion_method,
                with_gradient_features=with_gradient_features,
                with_gradient_rotations=with_gradient_rotations,
            )
            for _ in range(int(n_blocks))
        )
        self.last_linear = nn.Linear(int(width), self.out_channels)

    def forward(
        self,
        x: torch.Tensor,
        mass: torch.Tensor,
        evals: torch.Tensor,
        evecs: torch.Tensor,
        gradX: SparseOps | None = None,  # noqa: N803 (the field names of the shape)
        gradY: SparseOps | None = None,  # noqa: N803
        **ignored: object,
    ) -> torch.Tensor:
        """Per-vertex features.

        Args:
            x: ``[V, C_in]`` or ``[B, V, C_in]`` input features (e.g. HKS).
            mass: ``[V]`` or ``[B, V]``.
            evals: ``[K]`` or ``[B, K]``.
            evecs: ``[V, K]`` or ``[B, V, K]``.
            gradX: torch sparse ``[V, V]``; batched: a list/tuple of ``B`` of them (see
                :func:`apply_operator`). Required with gradient features.
            gradY: like ``gradX``.
            **ignored: other shape fields (e.g. ``shot``), accepted so that every backbone can
                be called as ``backbone(x, **fields)``.

        Returns:
            ``[V, C_out]`` or ``[B, V, C_out]``.
        """
        if x.dim() not in (2, 3) or x.shape[-1] != self.in_channels:
            raise ShapeError(
                f"x must be [V, {self.in_channels}] or [B, V, {self.in_channels}], "
                f"got {tuple(x.shape)}"
            )
        if evecs.dim() not in (2, 3) or evecs.shape[-2] != x.shape[-2]:
            raise ShapeError(
                f"evecs {tuple(evecs.shape)} do not match x {tuple(x.shape)}: expected [V, K] or "
                "[B, V, K] with the same V"
            )
        if self.with_gradient_features and (gradX is None or gradY is None):
            raise ShapeError(
                "DiffusionNet with gradient features needs gradX and gradY; compute them with "
                "rfmnet.geometry.gradients.gradient_operators (converted by "
                "rfmnet.geometry.sparse.to_torch_sparse) or build it with "
                "with_gradient_features=False"
            )
        h = self.first_linear(x)
        for block in self.blocks:
            h = block(h, mass, evals, evecs, gradX, gradY)
        out = self.last_linear(h)
        if self._last_activation is not None:
            out = self._last_activation(out)
        return out
