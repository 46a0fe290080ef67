"""Thin ``nn.Module`` wrappers, one per ``fmap=`` config choice, and their registry.

All modules share one call signature (the features and the
:class:`~rfmnet.fmap.spectrum.Spectrum` of each shape) and return a :class:`FmapOutput`:

>>> fmap = build_fmap("wavelet", n_scales=5)
>>> out = fmap(feat_x, feat_y, spec_x, spec_y)
>>> out.C.shape  # [B, kx, ky]

- ``lstsq``: Eq. (2), optionally Laplacian-commutativity regularized.
- ``ot``: Sinkhorn soft map (Eq. 3) and its functional map (Eq. 4).
- ``wavelet``: the ``ot`` map filtered by the Meyer wavelet weights (Eq. 6), RFMNet's default.

``ot`` and ``wavelet`` take ``mode``, the mode of :func:`rfmnet.fmap.sinkhorn.sinkhorn`: ``dense``
(default, ``P`` a tensor with the memory-lean backward), ``lean`` / ``online`` (``P`` a
:class:`SoftMap` operator, one ``[m, n]`` buffer / none), ``naive`` (plain autograd reference).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from rfmnet.errors import ConfigError
from rfmnet.fmap.lstsq import fmap_lstsq
from rfmnet.fmap.meyer import DEFAULT_N_SCALES
from rfmnet.fmap.sinkhorn import (
    DEFAULT_N_ITER,
    DEFAULT_SIGMA,
    SoftMap,
    check_args,
    check_marginals,
    sinkhorn,
)
from rfmnet.fmap.spectral import pull_back
from rfmnet.fmap.spectrum import Spectrum
from rfmnet.fmap.wavelet import wavelet_filter
from rfmnet.registry import Registry

FMAP_REGISTRY = Registry("fmap", package="rfmnet.fmap")
"""Registry of ``fmap=`` names to :class:`FmapModule` classes; a class in any module of
:mod:`rfmnet.fmap` registers itself with ``@FMAP_REGISTRY.register("name")``."""


@dataclass
class FmapOutput:
    """What a functional-map module returns.

    Attributes:
        C: ``[B, kx, ky]`` (or ``[kx, ky]``) the map to use downstream (filtered for ``wavelet``).
        C_raw: the map before wavelet filtering (the same tensor as ``C`` for ``lstsq``, ``ot``).
        P: ``[B, m, n]`` (or ``[m, n]``) Sinkhorn soft map, ``None`` for ``lstsq``; a
            :class:`SoftMap` operator (``P @ Z``, ``.dense()``) in modes ``lean`` and ``online``.
        P_evecs_y: ``[B, m, ky]`` (or ``[m, ky]``) ``P Phi_N``, the product that Eq. (4) needs,
            kept so that Eq. (7) reuses it (``P Phi_N C^T = (P Phi_N) C^T``) instead of a second
            product with ``P``; ``None`` for ``lstsq``.
    """

    C: torch.Tensor
    C_raw: torch.Tensor
    P: torch.Tensor | SoftMap | None = None
    P_evecs_y: torch.Tensor | None = None


class FmapModule(nn.Module):
    """Shared truncation to ``k`` eigenpairs; subclasses implement ``_compute``.

    Attributes:
        gives_soft_map: the module's output carries a soft map ``P`` (``loss=unsup`` needs one).
    """

    gives_soft_map: bool = False

    def __init__(self, k: int | tuple[int, int] | None = None) -> None:
        super().__init__()
        if k is None:
            self.k = None
        else:
            kx, ky = (k, k) if isinstance(k, int) else (int(k[0]), int(k[1]))
            if kx < 1 or ky < 1:
                raise ConfigError(f"fmap k must be >= 1, got {k}")
            self.k = (kx, ky)

    def forward(
        self, feat_x: torch.Tensor, feat_y: torch.Tensor, spec_x: Spectrum, spec_y: Spectrum
    ) -> FmapOutput:
        """Compute the functional map of a pair.

        Args:
            feat_x: ``[B, m, q]`` or ``[m, q]`` features on M.
            feat_y: ``[B, n, q]`` or ``[n, q]`` features on N.
            spec_x: spectrum of M, ``evecs [B, m, Kx]`` or ``[m, Kx]`` (batched like the
                features).
            spec_y: spectrum of N, ``evecs [B, n, Ky]`` or ``[n, Ky]``.

        Returns:
            :class:`FmapOutput` with ``C`` of size ``[kx, ky]`` = ``k`` (default ``[Kx, Ky]``).
        """
        if self.k is not None:
            kx, ky = self.k
            if spec_x.k < kx or spec_y.k < ky:
                raise ConfigError(
                    f"fmap k = {self.k} but only {spec_x.k} / {spec_y.k} eigenpairs were given; "
                    "lower k or precompute more eigenpairs"
                )
            spec_x, spec_y = spec_x.truncate(kx), spec_y.truncate(ky)
        return self._compute(feat_x, feat_y, spec_x, spec_y)

    def _compute(
        self, feat_x: torch.Tensor, feat_y: torch.Tensor, spec_x: Spectrum, spec_y: Spectrum
    ) -> FmapOutput:  # pragma: no cover
        raise NotImplementedError


@FMAP_REGISTRY.register("lstsq")
class LstsqFmap(FmapModule):
    """``fmap=lstsq``: descriptor preservation, Eq. (2).

    Args:
        lambda_reg: Laplacian-commutativity weight ``mu`` (0: plain Eq. 2).
        k: eigenpairs to use, an int or ``(kx, ky)``; ``None`` uses all given.
    """

    def __init__(self, lambda_reg: float = 0.0, k: int | tuple[int, int] | None = None) -> None:
        super().__init__(k)
        if lambda_reg < 0:
            raise ConfigError(f"lstsq lambda_reg must be >= 0, got {lambda_reg}")
        self.lambda_reg = float(lambda_reg)

    def _compute(self, feat_x, feat_y, spec_x, spec_y):
        C = fmap_lstsq(feat_x, feat_y, spec_x, spec_y, self.lambda_reg)
        return FmapOutput(C=C, C_raw=C, P=None)

    def extra_repr(self) -> str:
        return f"lambda_reg={self.lambda_reg}, k={self.k}"


@FMAP_REGISTRY.register("ot")
class OTFmap(FmapModule):
    """``fmap=ot``: Sinkhorn soft map (Eq. 3) converted to a functional map (Eq. 4).

    Args:
        sigma: Sinkhorn temperature.
        n_iter: Sinkhorn rounds.
        k: eigenpairs to use, an int or ``(kx, ky)``; ``None`` uses all given.
        mode: how ``P`` is computed and stored: ``dense``, ``lean``, ``online`` or ``naive``.
        marginals: the Sinkhorn marginals: ``uniform`` (every vertex weighs the same: the
            authors' code) or ``area`` (the lumped vertex areas ``spec.mass``: the plan moves
            surface measure, so a locally refined mesh or an uneven sampling does not pull the
            map towards its dense regions).
    """

    gives_soft_map = True

    def __init__(
        self,
        sigma: float = DEFAULT_SIGMA,
        n_iter: int = DEFAULT_N_ITER,
        k: int | tuple[int, int] | None = None,
        mode: str = "dense",
        marginals: str = "uniform",
    ) -> None:
        super().__init__(k)
        check_args(sigma, n_iter, mode=mode)
        self.sigma = float(sigma)
        self.n_iter = int(n_iter)
        self.mode = mode
        self.marginals = check_marginals(marginals)

    def _soft(self, feat_x, feat_y, spec_x, spec_y):
        area = self.marginals == "area"
        P = sinkhorn(
            feat_x,
            feat_y,
            sigma=self.sigma,
            n_iter=self.n_iter,
            mode=self.mode,
            mass_x=spec_x.mass if area else None,
            mass_y=spec_y.mass if area else None,
        )
        pulled = pull_back(P, spec_y.evecs)  # [B, m, ky]: P Phi_N
        return P, pulled, spec_x.project(pulled)  # Eq. (4): Phi_M^T A_M P Phi_N

    def _compute(self, feat_x, feat_y, spec_x, spec_y):
        P, pulled, C = self._soft(feat_x, feat_y, spec_x, spec_y)
        return FmapOutput(C=C, C_raw=C, P=P, P_evecs_y=pulled)

    def extra_repr(self) -> str:
        return (
            f"sigma={self.sigma}, n_iter={self.n_iter}, k={self.k}, mode={self.mode}, "
            f"marginals={self.marginals}"
        )


@FMAP_REGISTRY.register("wavelet")
class WaveletFmap(OTFmap):
    """``fmap=wavelet``: the ``ot`` map filtered by Meyer wavelet preservation (Eq. 6).

    Args:
        sigma: Sinkhorn temperature.
        n_iter: Sinkhorn rounds.
        n_scales: ``L``, number of wavelets (the bank has ``L + 1`` filters).
        include_scaling: include the scaling function (SPEC) or only the wavelets (paper Eq. 6).
        k: eigenpairs to use, an int or ``(kx, ky)``; ``None`` uses all given.
        mode: how ``P`` is computed and stored: ``dense``, ``lean``, ``online`` or ``naive``.
        marginals: the Sinkhorn marginals, ``uniform`` (the authors') or ``area`` (see
            :class:`OTFmap`).
    """

    def __init__(
        self,
        sigma: float = DEFAULT_SIGMA,
        n_iter: int = DEFAULT_N_ITER,
        n_scales: int = DEFAULT_N_SCALES,
        include_scaling: bool = True,
        k: int | tuple[int, int] | None = None,
        mode: str = "dense",
        marginals: str = "uniform",
    ) -> None:
        super().__init__(sigma=sigma, n_iter=n_iter, k=k, mode=mode, marginals=marginals)
        if n_scales < 1:
            raise ConfigError(f"wavelet n_scales must be >= 1, got {n_scales}; the paper uses 5")
        self.n_scales = int(n_scales)
        self.include_scaling = bool(include_scaling)

    def _compute(self, feat_x, feat_y, spec_x, spec_y):
        P, pulled, C_raw = self._soft(feat_x, feat_y, spec_x, spec_y)
        C = wavelet_filter(C_raw, spec_x.evals, spec_y.evals, self.n_scales, self.include_scaling)
        return FmapOutput(C=C, C_raw=C_raw, P=P, P_evecs_y=pulled)

    def extra_repr(self) -> str:
        return f"{super().extra_repr()}, n_scales={self.n_scales}, scaling={self.include_scaling}"


def build_fmap(name: str, **kwargs: object) -> FmapModule:
    """Build the functional-map module of a ``fmap=`` config choice.

    Args:
        name: a name of :data:`FMAP_REGISTRY` (``lstsq``, ``ot``, ``wavelet``, or one registered
            in another module of :mod:`rfmnet.fmap`).
        **kwargs: constructor arguments of that module.

    Raises:
        ConfigError: unknown name, arguments the module does not take, or required ones missing.
    """
    return FMAP_REGISTRY.build(name, **kwargs)
