"""The training loss of a ``loss=`` config choice: one main term plus weighted structural terms.

>>> loss_fn = build_loss("unsup", w_orth=0.0)
>>> out = fmap(feat_x, feat_y, spec_x, spec_y)         # FmapOutput of the pair (x, y)
>>> loss, parts = loss_fn(out, spec_x, spec_y, batch)  # parts: {"unsup": ..., ...}, detached

``spec_x`` / ``spec_y`` are the shapes' :class:`~rfmnet.fmap.spectrum.Spectrum`; ``batch`` (the
pair's dict) is read only for the ground truth of the supervised terms.

Main terms (``name``):

- ``unsup``: RFMNet's Eq. (7) on the filtered map ``out.C`` and the soft map ``out.P`` (needs
  ``fmap=ot`` or ``fmap=wavelet``).
- ``fmap_sup``: GeomFMNet's ``||C - C_gt||^2`` with ``C_gt`` from the ground-truth rows
  (``batch["x"]["corres"]``, ``batch["y"]["corres"]``).
- ``fmnet_sup``: FMNet's soft geodesic error; needs the rows and ``batch["y"]["geo_rows"]``
  ``[R, n]``, the distances on N from each ``corres_y[r]``. It uses ``out.P`` when there is one
  and FMNet's soft map from ``out.C`` otherwise (``fmnet_soft``).

Structural terms (weights ``w_orth``, ``w_bij``, ``w_lap``, ``w_desc``, all 0 by default) act on
``out.C``. ``w_sup`` (0 by default) adds the supervised ``||C - C_gt||^2`` of ``fmap_sup`` to any
main term: Eq. (7) is the same for a map and its left-right mirror image, so on a training set
with exact ground truth (the synthetic humans) this term is what tells the two apart.
Bijectivity needs the map of the reversed pair: pass ``out_yx``, the :class:`FmapOutput` of the
pair (y, x), to :meth:`FmapLoss.forward`. Descriptor preservation needs
the learned features: pass ``feat_x`` / ``feat_y``.

What a loss needs beyond the pair's map, its features and its shapes' spectra, it declares in
:attr:`FmapLoss.needs`: ``"reverse_map"`` (``out_yx``, from the fmap block) and ``"geo_rows"``
(``batch["y"]["geo_rows"]``, from the training data).

Each main term is a subclass of :class:`FmapLoss` registered in :data:`LOSSES` under its name
(``@LOSSES.register("name")``, in this module or any other module of :mod:`rfmnet.losses`); it
implements :meth:`FmapLoss._main` and, when it needs more than the map, ``_main_needs`` and
``_check_main``.
"""

from __future__ import annotations

import torch
from torch import nn

from rfmnet.errors import ConfigError
from rfmnet.fmap.modules import FMAP_REGISTRY, FmapOutput
from rfmnet.fmap.spectrum import Spectrum
from rfmnet.losses._common import check_reduction
from rfmnet.losses.structural import (
    bijectivity_penalty,
    descriptor_penalty,
    laplacian_penalty,
    orthogonality_penalty,
)
from rfmnet.losses.supervised import (
    fmap_sup_loss,
    fmnet_soft_geodesic_loss,
    fmnet_soft_rows,
    gt_fmap,
)
from rfmnet.losses.unsupervised import rfm_unsup_loss
from rfmnet.registry import Registry

LOSSES = Registry("loss", package="rfmnet.losses")
"""Registry of ``loss=`` names to :class:`FmapLoss` subclasses (``unsup``, ``fmap_sup``,
``fmnet_sup``, in that order)."""
LOSS_NAMES = LOSSES  # the older name: iterating the registry gives the names
FMNET_SOFT = ("auto", "P", "C")
WEIGHTS = ("w_orth", "w_bij", "w_lap", "w_desc", "w_sup")
REVERSE_MAP = "reverse_map"  # a need: the FmapOutput of the reversed pair (y, x)
GEO_ROWS = "geo_rows"  # a need: batch["y"]["geo_rows"], geodesic rows on N

_CORRES_WHY = "ground-truth correspondences (.vts) for the training set"
_GEO_WHY = (
    "geodesic distance rows batch['y']['geo_rows'] [R, n] (row r: distances on N from "
    "corres_y[r]; from dist/*.mat or computed geodesics) for the training set"
)


class FmapLoss(nn.Module):
    """A main term (a subclass's :meth:`_main`) plus weighted SURFMNet-style penalties on the map.

    ``loss = w_main * main + w_orth * orth + w_bij * bij + w_lap * lap + w_desc * desc``; a term
    with weight 0 is neither computed nor required. Build a subclass by name with
    :func:`build_loss`.

    Args:
        w_orth: weight of the orthogonality penalty ``||C^T C - I||^2``.
        w_bij: weight of the bijectivity penalty ``||C_xy C_yx - I||^2`` (needs ``out_yx``).
        w_lap: weight of the Laplacian-commutativity penalty (max-normalized eigenvalues).
        w_desc: weight of descriptor preservation ``||C D_hat_N - D_hat_M||^2`` (needs features).
        w_sup: weight of the supervised ``||C - C_gt||^2`` (``fmap_sup``'s term, reduced by
            ``penalty_reduction``; needs the pair's ground-truth rows).
        w_main: weight of the main term (0: structural terms only, SURFMNet-style).
        reduction: reduction of the main term, ``"mean"`` or ``"sum"``; ``None`` takes the
            default of the term, :attr:`default_reduction` (``unsup``: mean, as the authors'
            code; ``fmap_sup``: sum, the squared Frobenius norm). ``fmnet_sup`` always averages
            over rows and takes none.
        penalty_reduction: reduction of the structural terms (``"sum"``, as SURFMNet).
        bij_symmetric: also penalize ``||C_yx C_xy - I||^2``.
        normalize_evals: scale eigenvalues by their max in the Laplacian term.

    Attributes:
        name: the ``loss=`` name, also the key of the main term in the ``parts`` of
            :meth:`forward` (a subclass sets it to the name it registers under).
        default_reduction: the main term's reduction when ``reduction`` is ``None``.

    Raises:
        ConfigError: unknown option, negative weights, or no active term.
    """

    name: str = ""
    default_reduction: str | None = "mean"

    def __init__(
        self,
        w_orth: float = 0.0,
        w_bij: float = 0.0,
        w_lap: float = 0.0,
        w_desc: float = 0.0,
        w_sup: float = 0.0,
        w_main: float = 1.0,
        reduction: str | None = None,
        penalty_reduction: str = "sum",
        bij_symmetric: bool = False,
        normalize_evals: bool = True,
    ) -> None:
        super().__init__()
        weights = {"w_main": w_main, "w_orth": w_orth, "w_bij": w_bij, "w_lap": w_lap}
        weights["w_desc"], weights["w_sup"] = w_desc, w_sup
        for key, value in weights.items():
            if not float(value) >= 0:  # also catches NaN
                raise ConfigError(f"loss weight {key} must be >= 0, got {value}")
        if all(float(v) == 0 for v in weights.values()):
            raise ConfigError(
                "the loss has no active term: w_main and all structural weights are 0; set "
                "w_main > 0 or one of w_orth, w_bij, w_lap, w_desc, w_sup"
            )
        if reduction is not None:
            check_reduction(reduction)
        check_reduction(penalty_reduction)
        self.w_main, self.w_orth, self.w_bij = float(w_main), float(w_orth), float(w_bij)
        self.w_lap, self.w_desc, self.w_sup = float(w_lap), float(w_desc), float(w_sup)
        self.reduction = reduction if reduction is not None else self.default_reduction
        self.penalty_reduction = penalty_reduction
        self.bij_symmetric = bool(bij_symmetric)
        self.normalize_evals = bool(normalize_evals)

    @property
    def needs(self) -> frozenset[str]:
        """The inputs this loss reads beyond the pair's map, its features and its shapes'
        spectra: :data:`REVERSE_MAP` (``out_yx``, for ``w_bij > 0``) and :data:`GEO_ROWS`
        (``batch["y"]["geo_rows"]``, for the main term of ``fmnet_sup``)."""
        needs = set(self._main_needs()) if self.w_main > 0 else set()
        if self.w_bij > 0:
            needs.add(REVERSE_MAP)
        return frozenset(needs)

    def _main_needs(self) -> frozenset[str]:
        """What the main term needs beyond the map, the features and the spectra (see
        :attr:`needs`); subclasses that need more override it."""
        return frozenset()

    # ------------------------------------------------------------------ set-up checks
    def check_setup(
        self,
        fmap: str | None = None,
        has_corres: bool | None = None,
        has_geo_rows: bool | None = None,
    ) -> None:
        """Fail before training when the rest of the configuration cannot feed this loss.

        Args:
            fmap: the ``fmap=`` choice (``lstsq`` gives no soft map ``P``).
            has_corres: whether the training set has ground-truth correspondences.
            has_geo_rows: whether batches will carry ``batch["y"]["geo_rows"]``.

        Raises:
            ConfigError: saying which loss needs what. ``None`` arguments are not checked.
        """
        if self.w_main > 0:
            self._check_main(fmap, has_corres, has_geo_rows)
        if self.w_sup > 0:
            self._check_corres(has_corres, what="w_sup > 0")

    def _check_main(
        self, fmap: str | None, has_corres: bool | None, has_geo_rows: bool | None
    ) -> None:
        """The main term's part of :meth:`check_setup` (same arguments); nothing by default."""

    # ------------------------------------------------------------------ forward
    def forward(
        self,
        out: FmapOutput,
        spec_x: Spectrum,
        spec_y: Spectrum,
        batch: dict | None = None,
        out_yx: FmapOutput | None = None,
        feat_x: torch.Tensor | None = None,
        feat_y: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Loss of one pair or a batch of pairs (batches are averaged over their pairs).

        The spectra may have more eigenpairs than ``out.C``; the first ``k_M`` / ``k_N`` are used.

        Args:
            out: functional-map output of the pair (x, y): ``C [B, k_M, k_N]`` (or unbatched),
                ``P [B, m, n]`` or ``None``.
            spec_x: spectrum of x (M), ``evecs [B, m, >=k_M]`` or ``[m, >=k_M]``.
            spec_y: spectrum of y (N), ``evecs [B, n, >=k_N]`` or ``[n, >=k_N]``.
            batch: the pair's ground truth, for ``fmap_sup`` / ``fmnet_sup``: ``{"x": sx,
                "y": sy, ...}`` where each side holds ``corres [B, R]`` (or ``[R]``) long
                (``-1``: missing row) and, on ``"y"``, ``geo_rows [B, R, n]`` (distances on N
                from ``corres[r]``) for ``fmnet_sup``; the shapes' tensors of a
                ``PairDataset`` item hold them. ``None``: no ground truth.
            out_yx: functional-map output of the reversed pair (y, x), for ``w_bij > 0``.
            feat_x: ``[B, m, q]`` or ``[m, q]`` learned features of x, for ``w_desc > 0``.
            feat_y: ``[B, n, q]`` or ``[n, q]`` learned features of y, for ``w_desc > 0``.

        Returns:
            ``(loss, parts)``: the scalar loss and the unweighted, detached value of every active
            term (keys ``unsup`` / ``fmap_sup`` / ``fmnet_sup``, ``orth``, ``bij``, ``lap``,
            ``desc``, ``sup``).

        Raises:
            ConfigError: a required input is missing (the message names the loss and the input).
        """
        sx, sy = self._sides(batch)
        terms: list[tuple[str, float, torch.Tensor]] = []
        if self.w_main > 0:
            terms.append((self.name, self.w_main, self._main(out, spec_x, spec_y, sx, sy)))
        terms += self._structural_terms(out.C, spec_x, spec_y, out_yx, feat_x, feat_y)
        if self.w_sup > 0:
            value = self._supervised(
                out.C, spec_x, spec_y, sx, sy, self.penalty_reduction, what="w_sup > 0"
            )
            terms.append(("sup", self.w_sup, value))
        loss = sum(w * v for _, w, v in terms)
        parts = {key: v.detach() for key, _, v in terms}
        return loss, parts

    def _structural_terms(
        self,
        C: torch.Tensor,
        spec_x: Spectrum,
        spec_y: Spectrum,
        out_yx: FmapOutput | None,
        feat_x: torch.Tensor | None,
        feat_y: torch.Tensor | None,
    ) -> list[tuple[str, float, torch.Tensor]]:
        """``(key, weight, value)`` of every active structural term on ``C [B, k_M, k_N]``, in
        the order orth, bij, lap, desc (arguments of :meth:`forward`)."""
        terms: list[tuple[str, float, torch.Tensor]] = []
        if self.w_orth > 0:
            terms.append(("orth", self.w_orth, orthogonality_penalty(C, self.penalty_reduction)))
        if self.w_bij > 0:
            terms.append(("bij", self.w_bij, self._bijectivity(C, out_yx)))
        if self.w_lap > 0:
            lx, ly = spec_x.evals, spec_y.evals
            value = laplacian_penalty(
                C, lx, ly, normalize=self.normalize_evals, reduction=self.penalty_reduction
            )
            terms.append(("lap", self.w_lap, value))
        if self.w_desc > 0:
            terms.append(("desc", self.w_desc, self._descriptor(C, spec_x, spec_y, feat_x, feat_y)))
        return terms

    def _supervised(
        self,
        C: torch.Tensor,
        spec_x: Spectrum,
        spec_y: Spectrum,
        sx: dict,
        sy: dict,
        reduction: str,
        what: str | None = None,
    ) -> torch.Tensor:
        """``||C - C_gt||^2`` of the map ``C [B, kx, ky]`` and the pair's ground truth
        (``what``: the term's name in an error, see :meth:`_corres`)."""
        cx, cy = self._corres(sx, sy, what=what)
        kx, ky = C.shape[-2:]
        with torch.no_grad():  # the target: no gradient flows into the ground truth
            C_gt = gt_fmap(cx, cy, spec_x.truncate(kx), spec_y.truncate(ky))
        return fmap_sup_loss(C, C_gt.to(C.dtype), reduction)

    def _bijectivity(self, C: torch.Tensor, out_yx: FmapOutput | None) -> torch.Tensor:
        """The bijectivity penalty of ``C`` and the reversed pair's map ``out_yx.C``."""
        if out_yx is None:
            raise ConfigError(
                "w_bij > 0 needs the functional map of the reversed pair: pass out_yx (the "
                "FmapOutput of (y, x)) to the loss, or set w_bij = 0"
            )
        return bijectivity_penalty(C, out_yx.C, self.bij_symmetric, self.penalty_reduction)

    def _descriptor(
        self,
        C: torch.Tensor,
        spec_x: Spectrum,
        spec_y: Spectrum,
        feat_x: torch.Tensor | None,
        feat_y: torch.Tensor | None,
    ) -> torch.Tensor:
        """The descriptor-preservation penalty of ``C [B, kx, ky]`` on the learned features
        ``feat_x [B, m, q]`` / ``feat_y [B, n, q]``, projected on the first ``kx`` / ``ky``
        eigenvectors."""
        if feat_x is None or feat_y is None:
            raise ConfigError(
                "w_desc > 0 needs the learned features of both shapes: pass feat_x and "
                "feat_y to the loss, or set w_desc = 0"
            )
        kx, ky = C.shape[-2:]
        coef_x = spec_x.truncate(kx).project(feat_x)  # [B, kx, q]
        coef_y = spec_y.truncate(ky).project(feat_y)  # [B, ky, q]
        return descriptor_penalty(C, coef_x, coef_y, self.penalty_reduction)

    def _sides(self, batch: dict | None) -> tuple[dict, dict]:
        """The ground-truth dicts of x and y (empty without a batch)."""
        if batch is None:
            return {}, {}
        for side in ("x", "y"):
            if not isinstance(batch.get(side, {}), dict):
                raise ConfigError(
                    f"loss={self.name} reads batch['{side}'] as a dict of the shape's tensors "
                    f"(corres, geo_rows, ...); got {type(batch[side]).__name__}"
                )
        return batch.get("x", {}), batch.get("y", {})

    def _main(
        self, out: FmapOutput, spec_x: Spectrum, spec_y: Spectrum, sx: dict, sy: dict
    ) -> torch.Tensor:
        """The main term (unweighted, averaged over a batch), implemented by each subclass.

        Args:
            out: the pair's functional-map output.
            spec_x: spectrum of x, with at least the map's ``k_M`` eigenpairs.
            spec_y: spectrum of y, with at least ``k_N``.
            sx: the ground truth of x (``batch["x"]``; ``{}`` without a batch).
            sy: the ground truth of y (``batch["y"]``).
        """
        raise NotImplementedError(f"{type(self).__name__} implements no main term (_main)")

    def _corres(
        self, sx: dict, sy: dict, what: str | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The ground-truth rows ``(corres_x, corres_y)`` of a pair, for supervised terms
        (``what`` names the term in the error; default: the loss)."""
        cx, cy = sx.get("corres"), sy.get("corres")
        if cx is None or cy is None:
            missing = " and ".join(
                f"batch['{s}']['corres']" for s, c in (("x", cx), ("y", cy)) if c is None
            )
            who, fix = self._needs_truth(what)
            raise ConfigError(
                f"{who} needs {_CORRES_WHY}: {missing} is missing; add corres/*.vts to the "
                f"dataset or {fix}"
            )
        return cx, cy

    def _check_corres(self, has_corres: bool | None, what: str | None = None) -> None:
        """Raise :class:`ConfigError` when the training set has no ground truth (``what``
        names the term that needs it; default: the loss)."""
        if has_corres is False:
            who, fix = self._needs_truth(what)
            raise ConfigError(f"{who} needs {_CORRES_WHY}; or {fix}")

    def _needs_truth(self, what: str | None) -> tuple[str, str]:
        """``(who, fix)`` of a missing-ground-truth error: the term ``what`` (set it to 0), or
        by default the loss itself (use loss=unsup)."""
        return (what, "set it to 0") if what else (f"loss={self.name}", "use loss=unsup")

    def extra_repr(self) -> str:
        weights = ", ".join(f"{k}={getattr(self, k)}" for k in ("w_main", *WEIGHTS))
        return f"name={self.name}, {weights}, reduction={self.reduction}"


def _gives_soft_map(fmap: str) -> bool:
    """Whether the ``fmap=`` choice outputs a soft map ``P`` (its class's ``gives_soft_map``)."""
    return fmap in FMAP_REGISTRY and FMAP_REGISTRY[fmap].gives_soft_map


def _no_p_message(fmap: str) -> str:
    return (
        f"loss=unsup (Eq. 7) needs the Sinkhorn soft map P, which fmap={fmap} does not "
        "produce; use fmap=ot or fmap=wavelet, or a supervised loss (loss=fmap_sup)"
    )


@LOSSES.register("unsup")
class UnsupLoss(FmapLoss):
    """``loss=unsup``: RFMNet's Eq. (7) on the filtered map ``out.C`` and the soft map ``out.P``
    (needs ``fmap=ot`` or ``fmap=wavelet``); arguments of :class:`FmapLoss`."""

    name = "unsup"
    default_reduction = "mean"

    def _check_main(self, fmap, has_corres, has_geo_rows):
        if fmap is not None and not _gives_soft_map(fmap):
            raise ConfigError(_no_p_message(fmap))

    def _main(self, out, spec_x, spec_y, sx, sy):
        if out.P is None:
            raise ConfigError(_no_p_message("lstsq"))
        ex, ey = spec_x.evecs, spec_y.evecs
        return rfm_unsup_loss(out.P, ex, ey, out.C, self.reduction, p_evecs_y=out.P_evecs_y)


@LOSSES.register("fmap_sup")
class FmapSupLoss(FmapLoss):
    """``loss=fmap_sup``: GeomFMNet's ``||C - C_gt||^2`` with ``C_gt`` from the ground-truth
    rows; arguments of :class:`FmapLoss`."""

    name = "fmap_sup"
    default_reduction = "sum"

    def _check_main(self, fmap, has_corres, has_geo_rows):
        self._check_corres(has_corres)

    def _main(self, out, spec_x, spec_y, sx, sy):
        return self._supervised(out.C, spec_x, spec_y, sx, sy, self.reduction)


@LOSSES.register("fmnet_sup")
class FmnetSupLoss(FmapLoss):
    """``loss=fmnet_sup``: FMNet's soft geodesic error on ``out.P`` or FMNet's soft map from
    ``out.C``.

    Args:
        fmnet_soft: the soft map: ``"P"`` (Sinkhorn map, needs ``fmap=ot|wavelet``), ``"C"``
            (FMNet's soft map from ``out.C``) or ``"auto"`` (``P`` when present).
        **kwargs: the arguments of :class:`FmapLoss` but ``reduction`` (the term averages over
            the ground-truth rows).

    Raises:
        ConfigError: a reduction, an unknown ``fmnet_soft``, or a bad :class:`FmapLoss` option.
    """

    name = "fmnet_sup"
    default_reduction = None

    def __init__(self, fmnet_soft: str = "auto", **kwargs: object) -> None:
        if kwargs.get("reduction") is not None:
            raise ConfigError(
                "loss=fmnet_sup averages over the ground-truth rows and takes no reduction; "
                "leave reduction unset (null)"
            )
        if fmnet_soft not in FMNET_SOFT:
            raise ConfigError(
                f"unknown fmnet_soft {fmnet_soft!r}; valid choices: {', '.join(FMNET_SOFT)}"
            )
        super().__init__(**kwargs)
        self.fmnet_soft = fmnet_soft

    def _main_needs(self) -> frozenset[str]:
        return frozenset({GEO_ROWS})

    def _check_main(self, fmap, has_corres, has_geo_rows):
        if fmap is not None and not _gives_soft_map(fmap) and self.fmnet_soft == "P":
            raise ConfigError(
                f"loss=fmnet_sup with fmnet_soft=P needs the Sinkhorn soft map, which "
                f"fmap={fmap} does not produce; use fmap=ot|wavelet or fmnet_soft=auto"
            )
        self._check_corres(has_corres)
        if has_geo_rows is False:
            raise ConfigError(f"loss=fmnet_sup needs {_GEO_WHY}; or use loss=fmap_sup")

    def _main(self, out, spec_x, spec_y, sx, sy):
        cx, cy = self._corres(sx, sy)
        geo = sy.get("geo_rows")
        if geo is None:
            raise ConfigError(f"loss=fmnet_sup needs {_GEO_WHY}; or use loss=fmap_sup")
        use_p = self.fmnet_soft == "P" or (self.fmnet_soft == "auto" and out.P is not None)
        if use_p:
            if out.P is None:
                raise ConfigError(
                    "loss=fmnet_sup with fmnet_soft=P needs the Sinkhorn soft map P, which this "
                    "fmap does not produce; use fmap=ot|wavelet or fmnet_soft=auto"
                )
            return fmnet_soft_geodesic_loss(out.P, geo, cx, cy)
        rows = fmnet_soft_rows(out.C, spec_x.evecs, spec_y.evecs, cx)  # [B, R, n]
        return fmnet_soft_geodesic_loss(rows, geo, cx, cy, rows_given=True)


def build_loss(name: str, **kwargs: object) -> FmapLoss:
    """Build the loss of a ``loss=`` config choice.

    Args:
        name: a name of :data:`LOSSES` (``unsup``, ``fmap_sup``, ``fmnet_sup``, or one registered
            in another module of :mod:`rfmnet.losses`).
        **kwargs: options of :class:`FmapLoss` (``w_orth``, ``w_bij``, ``w_lap``, ``w_desc``,
            ``w_main``, ``reduction``, ...) and of the loss's own class (``fmnet_soft``).

    Raises:
        ConfigError: unknown name or option.
    """
    return LOSSES.build(name, **kwargs)
