"""``RFMNetModule``: backbone × functional-map strategy × loss, as a LightningModule.

One training step (one ordered pair, as in the paper) reads as features -> fmap -> loss -> guard:
features of both shapes from the shared backbone, a functional map from the ``fmap`` module
(Eq. 2, Eq. 4 or Eq. 6), the loss (Eq. 7, supervised variants, optional structural penalties),
one optimizer step (Adam by default) through the non-finite guard (:mod:`rfmnet.lit.guard`: a
NaN/Inf loss or gradient never reaches the weights). What the loss needs besides the map
(:attr:`FmapLoss.needs`) comes from the fmap block (the reversed pair's map) or from the data
module (geodesic rows).

The constructor takes plain dicts (the resolved ``backbone`` / ``fmap`` / ``loss`` / ``optim``
config groups), which Lightning stores in every checkpoint, so ``load_from_checkpoint(path)``
rebuilds the model with no other arguments.
"""

from __future__ import annotations

import logging
import math
import time

import lightning as L
import numpy as np
import torch

from rfmnet.backbones import build_backbone
from rfmnet.data.pairs import SHAPE_FIELDS
from rfmnet.errors import ConfigError
from rfmnet.fmap.functional import partial_k
from rfmnet.fmap.modules import build_fmap
from rfmnet.fmap.refine import DEFAULT_ZOOMOUT, check_refinement, refine_map
from rfmnet.fmap.spectrum import Spectrum
from rfmnet.geometry.descriptors import DESCRIPTOR_DIMS
from rfmnet.lit.guard import NonFiniteError, NonFiniteGuard
from rfmnet.lit.optim import (
    DEFAULT_FINAL_LR_RATIO,
    build_optimizer,
    build_schedule,
    schedule_length,
)
from rfmnet.losses import REVERSE_MAP, build_loss

__all__ = ["NonFiniteError", "RFMNetModule"]

log = logging.getLogger(__name__)


class RFMNetModule(L.LightningModule):
    """Deep functional maps with a configurable backbone, fmap block and loss.

    Args:
        backbone: ``{"name", "input_features", **constructor args}``.
        fmap: ``{"name", **constructor args}`` (``lstsq`` | ``ot`` | ``wavelet``).
        loss: ``{"name", **weights}`` (``unsup`` | ``fmap_sup`` | ``fmnet_sup``).
        optim: ``{"name", **optimizer options}``, e.g. ``{"name": "adam", "lr", "weight_decay"}``
            (``adam`` | ``adamw`` | ``sgd``, :mod:`rfmnet.lit.optim`).
        k: eigenpairs of the functional map (of the full shape, for partial pairs).
        partial: pairs are partial -> full; the partial side keeps ``k_M`` eigenpairs with
            ``λ^M_i <= λ^N_k`` (rectangular C).
        refine: test-time refinement of the map: ``None`` | ``zoomout`` | ``mwp``.
        zoomout: ``{"k_start", "step"}`` of the ZoomOut refinement.
        nonfinite_policy: ``skip`` | ``raise``.
        nonfinite_check: ``auto`` | ``eager`` | ``deferred`` (see :mod:`rfmnet.lit.guard`).
        max_skips_in_a_row: this many non-finite steps in a row stop the run with
            :class:`NonFiniteError` (the data or the settings are broken, and with the eager
            check skipped steps would repeat forever: they do not count toward ``max_steps``).
        config: the full resolved run config, stored for reference in checkpoints.
    """

    def __init__(
        self,
        backbone: dict,
        fmap: dict,
        loss: dict,
        optim: dict | None = None,
        k: int = 128,
        partial: bool = False,
        refine: str | None = None,
        zoomout: dict | None = None,
        nonfinite_policy: str = "skip",
        config: dict | None = None,
        nonfinite_check: str = "auto",
        max_skips_in_a_row: int = 50,
    ):
        super().__init__()
        self.save_hyperparameters()
        self.automatic_optimization = False  # the non-finite guard decides whether to step
        self.guard = NonFiniteGuard(nonfinite_policy, nonfinite_check, max_skips_in_a_row)
        check_refinement(refine)
        bb = dict(backbone)
        bb_name = bb.pop("name")
        self.feature = bb.pop("input_features", "hks")
        if self.feature not in DESCRIPTOR_DIMS:
            raise ConfigError(
                f"backbone.input_features={self.feature!r}; use one of {sorted(DESCRIPTOR_DIMS)}"
            )
        self.backbone = build_backbone(bb_name, in_channels=DESCRIPTOR_DIMS[self.feature], **bb)
        _check_fields(bb_name, self.backbone)
        fm = dict(fmap)
        self.fmap_name = fm.pop("name")
        self.k = int(k)
        self.partial = bool(partial)
        self.fmap = build_fmap(self.fmap_name, **fm)
        ls = dict(loss)
        self.loss_fn = build_loss(ls.pop("name"), **ls)
        self.loss_fn.check_setup(fmap=self.fmap_name)
        self.optim_cfg = dict(optim or {"name": "adam", "lr": 1e-3})
        self.refine = refine
        self.zoomout_cfg = dict(zoomout or DEFAULT_ZOOMOUT)
        self._step_start: float | None = None  # for the perf/iter_s log

    @property
    def n_skipped(self) -> int:
        """Training steps the non-finite guard skipped so far."""
        return self.guard.n_skipped

    @property
    def nonfinite_policy(self) -> str:
        """``skip`` | ``raise`` (the guard's policy; may be changed between runs)."""
        return self.guard.policy

    @nonfinite_policy.setter
    def nonfinite_policy(self, policy: str) -> None:
        self.guard.policy = policy

    # ------------------------------------------------------------------ model
    def features(self, shape: dict) -> torch.Tensor:
        """Learned features ``[V, C]`` of one shape (``shape_tensors`` dict): the backbone reads
        the input descriptor ``feat`` and the fields named in its ``required_fields``."""
        fields = {name: shape.get(name) for name in self.backbone.required_fields}
        return self.backbone(shape["feat"], **fields)

    def _spectra(self, x: dict, y: dict) -> tuple[Spectrum, Spectrum]:
        """The spectra of a pair's shapes truncated to the map's size: ``k`` eigenpairs (or all a
        shape has); for partial pairs ``k_M`` on x, those with ``λ^M_i <= λ^N_k``."""
        spec_x, spec_y = Spectrum.from_shape_tensors(x), Spectrum.from_shape_tensors(y)
        ky = min(self.k, spec_y.k)
        kx = min(self.k, spec_x.k)
        if self.partial:
            kx = partial_k(spec_x.evals, spec_y.evals[:ky], ky)
        return spec_x.truncate(kx), spec_y.truncate(ky)

    def forward(self, batch: dict):
        """Features and functional map of a pair.

        Returns:
            ``(out, feat_x, feat_y, spec_x, spec_y)`` with ``out`` an ``FmapOutput``
            (``C [kx, ky]``, ``C_raw``, ``P [m, n]``) and the shapes'
            :class:`~rfmnet.fmap.spectrum.Spectrum` truncated to the map's size. A shape dict
            may carry its learned features already (``"learned"``, set by the predictor in eval
            mode, where they do not change).
        """
        x, y = batch["x"], batch["y"]
        feat_x = x["learned"] if "learned" in x else self.features(x)
        feat_y = y["learned"] if "learned" in y else self.features(y)
        spec_x, spec_y = self._spectra(x, y)
        out = self.fmap(feat_x, feat_y, spec_x, spec_y)
        return out, feat_x, feat_y, spec_x, spec_y

    def compute_loss(
        self, batch: dict, out, feat_x, feat_y, spec_x: Spectrum, spec_y: Spectrum
    ) -> tuple[torch.Tensor, dict]:
        """``(loss, parts)`` of a pair's map (see :class:`~rfmnet.losses.FmapLoss`), with the
        reversed pair's map when the loss needs it; ``batch`` gives the ground truth."""
        out_yx = None
        if REVERSE_MAP in self.loss_fn.needs:  # the bijectivity penalty
            out_yx = self.fmap(feat_y, feat_x, spec_y, spec_x)
        return self.loss_fn(out, spec_x, spec_y, batch, out_yx=out_yx, feat_x=feat_x, feat_y=feat_y)

    # --------------------------------------------------------------- training
    def training_step(self, batch: dict, batch_idx: int):
        start = time.perf_counter()
        if self._step_start is not None:  # the whole previous iteration, data loading included
            self.log("perf/iter_s", start - self._step_start, on_step=True, batch_size=1)
        self._step_start = start
        batch = self._with_loss_inputs(batch)
        out, feat_x, feat_y, spec_x, spec_y = self(batch)
        loss, parts = self.compute_loss(batch, out, feat_x, feat_y, spec_x, spec_y)
        pair = f"{batch['x']['name']} -> {batch['y']['name']}"
        if not self.guard.step(self, self.optimizers(), loss, pair):
            return None
        scheduler = self.lr_schedulers()  # manual optimization: stepped here, with the optimizer
        if scheduler is not None:
            scheduler.step()
        self.log("perf/step_s", time.perf_counter() - start, on_step=True, batch_size=1)
        self.log("train/loss", loss.detach(), prog_bar=True, on_step=True, batch_size=1)
        for name, value in parts.items():
            if name != "loss":
                self.log(f"train/{name}", value.detach(), on_step=True, batch_size=1)
        return loss.detach()

    def _with_loss_inputs(self, batch: dict) -> dict:
        """The batch with what the loss needs from the training data (geodesic rows)."""
        needs = self.loss_fn.needs - {REVERSE_MAP}
        if not needs:
            return batch
        dm = getattr(self._trainer, "datamodule", None)
        if dm is None or not hasattr(dm, "add_loss_inputs"):
            raise ConfigError(
                f"loss={self.loss_fn.name} needs {sorted(needs)} in every training pair, which "
                "the training data module puts there: train with trainer.fit(model, "
                "datamodule=ShapePairDataModule(...))"
            )
        return dm.add_loss_inputs(batch, needs, seed=self.global_step)

    def on_train_start(self) -> None:
        self.guard.prepare_optimizers(self.trainer.optimizers, self.device)

    def on_train_end(self) -> None:
        self.guard.resolve_pending(self)

    def on_validation_start(self) -> None:
        self._step_start = None  # perf/iter_s measures training iterations, not validation
        self.guard.resolve_pending(self)
        self._val_start = time.perf_counter()
        self._val_pairs = 0

    def on_validation_epoch_end(self) -> None:
        start = getattr(self, "_val_start", None)
        if start is None or self.trainer.sanity_checking:
            return
        seconds = time.perf_counter() - start
        self.log("perf/val_s", seconds, on_epoch=True, batch_size=1)
        log.info(
            "validation at step %d: %d pairs in %.1f s (%.2f s per pair)",
            self.global_step,
            self._val_pairs,
            seconds,
            seconds / max(self._val_pairs, 1),
        )

    def configure_optimizers(self):
        """The ``optim`` config's optimizer (:data:`~rfmnet.lit.optim.OPTIMIZERS`), with the
        options the non-finite guard needs, and its learning-rate schedule when it has one
        (:func:`~rfmnet.lit.optim.build_schedule`, stepped every optimizer step)."""
        cfg = dict(self.optim_cfg)
        name = cfg.pop("name", "adam")
        schedule = cfg.pop("schedule", None)
        steps = cfg.pop("schedule_steps", None)
        final_ratio = cfg.pop("final_lr_ratio", DEFAULT_FINAL_LR_RATIO)
        cfg.update(self.guard.optimizer_options(self.device))
        optimizer = build_optimizer(name, self.parameters(), **cfg)
        if schedule is None:
            return optimizer
        steps = schedule_length(steps, self.trainer.max_steps)
        scheduler = build_schedule(optimizer, schedule, steps, final_ratio)
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": scheduler, "interval": "step"},
        }

    # ------------------------------------------------------------- prediction
    @torch.no_grad()
    def predict_p2p(self, batch: dict, refine: str | None | bool = False) -> np.ndarray:
        """Pointwise map ``[m]`` (numpy int64) from shape x to shape y of a pair.

        Args:
            batch: a pair (``PairDataset`` item).
            refine: ``False``: the module's ``refine`` setting; else ``None`` | ``zoomout`` |
                ``mwp``.
        """
        return self.predict_map(batch, refine=refine)[0]

    @torch.no_grad()
    def predict_map(
        self, batch: dict, refine: str | None | bool = False, zoomout: dict | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Pointwise and functional map of a pair: ``(p2p [m] int64, C [kx, ky] float32)``,
        numpy.

        ``p2p[i]`` is a vertex of y for vertex ``i`` of x; ``C`` is the model's map (``out.C``,
        coefficients on y to coefficients on x, before any refinement: ``refine`` changes only
        ``p2p``).

        Args:
            batch: a pair (``PairDataset`` item).
            refine: ``False``: the module's ``refine`` setting; else ``None`` | ``zoomout`` |
                ``mwp``.
            zoomout: ``{"k_start", "step"}`` of ZoomOut; missing or ``None`` values: the
                module's (its ``zoomout`` argument).
        """
        refine = self.refine if refine is False else refine
        zo = {**self.zoomout_cfg, **{k: v for k, v in (zoomout or {}).items() if v is not None}}
        out = self(batch)[0]
        spec_x, spec_y = (Spectrum.from_shape_tensors(batch[side]) for side in ("x", "y"))
        p2p = refine_map(  # zoomout grows the map up to every eigenpair of the shapes
            out.C,
            spec_x,
            spec_y,
            method=refine,
            k_start=int(zo.get("k_start", DEFAULT_ZOOMOUT["k_start"])),
            step=int(zo.get("step", DEFAULT_ZOOMOUT["step"])),
        )
        C = out.C.detach().float().cpu().numpy()
        return p2p.cpu().numpy().astype(np.int64), C

    # ------------------------------------------------------------- validation
    def validation_step(self, batch: dict, batch_idx: int):
        dm = getattr(self.trainer, "datamodule", None)
        sets = None if dm is None else dm.val_pair_sets(batch)
        if sets is None:
            return None
        source, target = sets  # with data.train_also: the pair's own dataset
        i, j = (int(t) for t in batch["index"])
        cx, cy = source.pair_corres(i, target, j)
        p2p = self.predict_p2p(batch, refine=None)
        from rfmnet.metrics import pair_geodesic_errors

        oracle = target.oracle(j)
        err = pair_geodesic_errors(p2p, cx, cy, oracle, norm=getattr(oracle, "scale", 1.0))
        value = 100.0 * float(err.mean()) if len(err) else math.nan
        self._val_pairs = getattr(self, "_val_pairs", 0) + 1
        self.log("val/geo_err", value, on_epoch=True, prog_bar=True, batch_size=1)
        return value


def _check_fields(name: str, backbone: torch.nn.Module) -> None:
    """Raise :class:`ConfigError` unless the backbone declares the shape fields it reads and the
    data provides them."""
    required = getattr(backbone, "required_fields", None)
    if required is None:
        raise ConfigError(
            f"backbone {name!r} declares no required_fields: give its class the tuple of shape "
            f"fields its forward(x, **fields) reads besides x (of {', '.join(SHAPE_FIELDS)})"
        )
    missing = [field for field in required if field not in SHAPE_FIELDS]
    if missing:
        raise ConfigError(
            f"backbone {name!r} reads the shape fields {missing} (its required_fields), which "
            f"the data does not provide; a shape's tensors hold {', '.join(SHAPE_FIELDS)} "
            "(rfmnet.data.pairs.shape_tensors): add the field there or drop it from "
            "required_fields"
        )
