"""``RFMNetModule``: backbone × functional-map strategy × loss, as a LightningModule.

One training step (one ordered pair, as in the paper): features of both shapes from the shared
backbone, a functional map from the ``fmap`` module (Eq. 2, Eq. 4 or Eq. 6), the loss (Eq. 7,
supervised variants, optional structural penalties), one Adam step. A non-finite loss or gradient
never reaches the weights: the step is skipped (or raises, ``nonfinite_policy=raise``) and the
pair's names are logged.

Two ways to check (``nonfinite_check``): ``eager`` reads the flag on the host before stepping (a
host sync: free on CPU); ``deferred`` never waits inside the step: the flag stays on the device
and goes to a fused Adam as ``found_inf`` (the kernel leaves weights, moments and step counts
untouched when it is set), and the host reads it one step later, once the next step's work is
queued, to log the pair or raise. ``auto`` (default): deferred on a GPU, eager on CPU. Deferred
steps count toward ``max_steps`` even when skipped.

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
from rfmnet.errors import ConfigError
from rfmnet.fmap.functional import mwp_refine, p2p_from_fmap, partial_k, zoomout
from rfmnet.fmap.modules import build_fmap
from rfmnet.losses import build_loss

log = logging.getLogger(__name__)

#: input channels of each descriptor
FEATURE_DIMS = {"hks": 16, "wks": 100, "xyz": 3, "shot": 352}
NONFINITE_POLICIES = ("skip", "raise")
NONFINITE_CHECKS = ("auto", "eager", "deferred")
REFINEMENTS = (None, "zoomout", "mwp")


class NonFiniteError(FloatingPointError):
    """A NaN/Inf loss or gradient under ``nonfinite_policy=raise``."""


class _PendingFlag:
    """A step's device-side non-finite flag, copied to the host without waiting for it.

    On a GPU the copy is queued behind the step's work (pinned memory, an event marks its end),
    so :meth:`is_set` later waits only for that step, not for whatever was queued after it.
    """

    def __init__(self, flag: torch.Tensor, pair: str, step: int):
        self.pair, self.step = pair, step
        self.event = None
        if flag.is_cuda:
            self.host = torch.empty((), dtype=flag.dtype, pin_memory=True)
            self.host.copy_(flag, non_blocking=True)
            self.event = torch.cuda.Event()
            self.event.record()
        else:
            self.host = flag

    def is_set(self) -> bool:
        if self.event is not None:
            self.event.synchronize()
        return bool(self.host > 0)


class RFMNetModule(L.LightningModule):
    """Deep functional maps with a configurable backbone, fmap block and loss.

    Args:
        backbone: ``{"name", "input_features", **constructor args}``.
        fmap: ``{"name", **constructor args}`` (``lstsq`` | ``ot`` | ``wavelet``).
        loss: ``{"name", **weights}`` (``unsup`` | ``fmap_sup`` | ``fmnet_sup``).
        optim: ``{"name": "adam", "lr", "weight_decay"}``.
        k: eigenpairs of the functional map (of the full shape, for partial pairs).
        partial: pairs are partial -> full; the partial side keeps ``k_M`` eigenpairs with
            ``λ^M_i <= λ^N_k`` (rectangular C).
        refine: test-time refinement of the map: ``None`` | ``zoomout`` | ``mwp``.
        zoomout: ``{"k_start", "step"}`` of the ZoomOut refinement.
        nonfinite_policy: ``skip`` | ``raise``.
        nonfinite_check: ``auto`` | ``eager`` | ``deferred`` (see the module docstring).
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
        if nonfinite_policy not in NONFINITE_POLICIES:
            raise ConfigError(
                f"nonfinite_policy={nonfinite_policy!r}; use one of {NONFINITE_POLICIES}"
            )
        if nonfinite_check not in NONFINITE_CHECKS:
            raise ConfigError(f"nonfinite_check={nonfinite_check!r}; use one of {NONFINITE_CHECKS}")
        if refine not in REFINEMENTS:
            raise ConfigError(f"refine={refine!r}; use one of null, zoomout, mwp")
        bb = dict(backbone)
        bb_name = bb.pop("name")
        self.feature = bb.pop("input_features", "hks")
        if self.feature not in FEATURE_DIMS:
            raise ConfigError(
                f"backbone.input_features={self.feature!r}; use one of {sorted(FEATURE_DIMS)}"
            )
        self.backbone = build_backbone(bb_name, in_channels=FEATURE_DIMS[self.feature], **bb)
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
        self.zoomout_cfg = dict(zoomout or {"k_start": 32, "step": 1})
        self.nonfinite_policy = nonfinite_policy
        self.nonfinite_check = nonfinite_check
        self.n_skipped = 0
        self.max_skips_in_a_row = int(max_skips_in_a_row)
        self._skips_in_a_row = 0
        self._pending: _PendingFlag | None = None  # the last deferred step's flag, unread
        self._step_start: float | None = None  # for the perf/iter_s log
        self.max_geo_rows = 1024

    # ------------------------------------------------------------------ model
    def features(self, shape: dict) -> torch.Tensor:
        """Learned features ``[V, C]`` of one shape (``shape_tensors`` dict)."""
        return self.backbone(
            shape["feat"],
            mass=shape["mass"],
            evals=shape["evals"],
            evecs=shape["evecs"],
            gradX=shape.get("gradX"),
            gradY=shape.get("gradY"),
        )

    def _spectral(self, x: dict, y: dict):
        ky = min(self.k, y["evals"].shape[-1])
        kx = min(self.k, x["evals"].shape[-1])
        if self.partial:
            kx = partial_k(x["evals"], y["evals"][:ky], ky)
        return (
            x["evecs"][..., :kx],
            y["evecs"][..., :ky],
            x["evals"][..., :kx],
            y["evals"][..., :ky],
        )

    def forward(self, batch: dict):
        """Features and functional map of a pair.

        Returns:
            ``(out, feat_x, feat_y, spectral)`` with ``out`` an ``FmapOutput`` (``C [kx, ky]``,
            ``C_raw``, ``P [m, n]``) and ``spectral = (evecs_x, evecs_y, evals_x, evals_y)``
            truncated to the map's size. A shape dict may carry its learned features already
            (``"learned"``, set by the predictor in eval mode, where they do not change).
        """
        x, y = batch["x"], batch["y"]
        feat_x = x["learned"] if "learned" in x else self.features(x)
        feat_y = y["learned"] if "learned" in y else self.features(y)
        spectral = self._spectral(x, y)
        evecs_x, evecs_y, evals_x, evals_y = spectral
        out = self.fmap(feat_x, feat_y, evecs_x, evecs_y, x["mass"], y["mass"], evals_x, evals_y)
        return out, feat_x, feat_y, spectral

    def _loss_batch(self, batch: dict, spectral) -> dict:
        evecs_x, evecs_y, evals_x, evals_y = spectral
        x = {**batch["x"], "evecs": evecs_x, "evals": evals_x}
        y = {**batch["y"], "evecs": evecs_y, "evals": evals_y}
        return {"x": x, "y": y}

    # --------------------------------------------------------------- training
    def training_step(self, batch: dict, batch_idx: int):
        start = time.perf_counter()
        if self._step_start is not None:  # the whole previous iteration, data loading included
            self.log("perf/iter_s", start - self._step_start, on_step=True, batch_size=1)
        self._step_start = start
        opt = self.optimizers()
        out, feat_x, feat_y, spectral = self(batch)
        loss_batch = self._loss_batch(batch, spectral)
        out_yx = None
        if self.loss_fn.w_bij > 0:  # the reversed pair's map, for the bijectivity penalty
            ex, ey, lx, ly = spectral
            out_yx = self.fmap(
                feat_y, feat_x, ey, ex, batch["y"]["mass"], batch["x"]["mass"], ly, lx
            )
        if self.loss_fn.name == "fmnet_sup":
            loss_batch["y"]["geo_rows"] = self._geo_rows(batch)
        loss, parts = self.loss_fn(out, loss_batch, out_yx=out_yx, feat_x=feat_x, feat_y=feat_y)
        pair = f"{batch['x']['name']} -> {batch['y']['name']}"
        if self.deferred_check:
            self._deferred_step(loss, pair, opt)
        elif not self._eager_step(loss, pair, opt):
            return None
        self.log("perf/step_s", time.perf_counter() - start, on_step=True, batch_size=1)
        self.log("train/loss", loss.detach(), prog_bar=True, on_step=True, batch_size=1)
        for name, value in parts.items():
            if name != "loss":
                self.log(f"train/{name}", value.detach(), on_step=True, batch_size=1)
        return loss.detach()

    @property
    def deferred_check(self) -> bool:
        """Whether non-finite steps are detected on the device (see the module docstring)."""
        if self.nonfinite_check == "auto":
            return self.device.type == "cuda"
        return self.nonfinite_check == "deferred"

    def _eager_step(self, loss: torch.Tensor, pair: str, opt) -> bool:
        """Backward and Adam step unless the loss or a gradient is non-finite (host checks)."""
        if not self._all_finite(loss):
            self._nonfinite("loss", pair, opt)
            return False
        opt.zero_grad(set_to_none=True)
        self.manual_backward(loss)
        grads = [p.grad for p in self.parameters() if p.grad is not None]
        if grads and not self._all_finite(torch.stack([g.abs().amax() for g in grads]).amax()):
            self._nonfinite("gradient", pair, opt)
            return False
        opt.step()
        self._skips_in_a_row = 0
        return True

    def _deferred_step(self, loss: torch.Tensor, pair: str, opt) -> None:
        """Backward and a fused Adam step that the device skips when the flag is set."""
        opt.zero_grad(set_to_none=True)
        self.manual_backward(loss)
        values = [loss.detach().reshape(1)]
        values += [p.grad.abs().amax().reshape(1) for p in self.parameters() if p.grad is not None]
        flag = (~torch.isfinite(torch.cat(values))).any().float()
        if self._trainer is not None and self.trainer.world_size > 1:
            flag = self.trainer.strategy.reduce(flag, reduce_op="max")  # skip on every rank
        self.resolve_pending(in_step=True)  # the previous step's work is done, this one's queued
        self._pending = _PendingFlag(flag, pair, self.global_step)
        inner = opt.optimizer
        inner.found_inf = flag
        try:
            opt.step()
        finally:
            del inner.found_inf

    def resolve_pending(self, in_step: bool = False) -> None:
        """Read the last deferred step's flag: log (or raise for) a skipped step."""
        pending, self._pending = self._pending, None
        if pending is not None and pending.is_set():
            self._report_nonfinite("loss or gradient", pending.pair, pending.step, in_step)
        elif pending is not None:
            self._skips_in_a_row = 0

    def on_train_start(self) -> None:
        if self.deferred_check:  # only the fused kernel takes found_inf, and the optimizer state
            for opt in self.trainer.optimizers:  # of a resumed eager run brings its own flags
                for group in opt.param_groups:
                    group["fused"], group["foreach"] = True, False

    def on_train_end(self) -> None:
        self.resolve_pending()

    def on_validation_start(self) -> None:
        self._step_start = None  # perf/iter_s measures training iterations, not validation
        self.resolve_pending()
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

    def _all_finite(self, value: torch.Tensor) -> bool:
        """``value`` is finite on every process (DDP ranks must skip a step together, or the
        gradient all-reduce of the others would wait forever)."""
        finite = torch.isfinite(value.detach()).float()
        if self._trainer is not None and self.trainer.world_size > 1:
            finite = self.trainer.strategy.reduce(finite, reduce_op="min")
        return bool(finite)

    def _geo_rows(self, batch: dict) -> torch.Tensor:
        """Geodesic rows ``[R, n]`` from each ground-truth target vertex (FMNet's loss), for at
        most ``max_geo_rows`` rows (a seeded subset per step when there are more)."""
        dm = getattr(self.trainer, "datamodule", None)
        if dm is None or "corres" not in batch["y"]:
            raise ConfigError("loss=fmnet_sup needs ground truth and the training datamodule")
        j = int(batch["index"][1])
        target = dm.full_set if self.partial else dm.train_set
        cy = batch["y"]["corres"].cpu().numpy()
        keep = np.flatnonzero((cy >= 0) & (batch["x"]["corres"].cpu().numpy() >= 0))
        if len(keep) > self.max_geo_rows:
            rng = np.random.default_rng(self.global_step)
            keep = np.sort(rng.choice(keep, self.max_geo_rows, replace=False))
        for side in ("x", "y"):
            batch[side]["corres"] = batch[side]["corres"][torch.as_tensor(keep)]
        rows = target.oracle(j).rows(cy[keep]) / getattr(target.oracle(j), "scale", 1.0)
        return torch.as_tensor(rows, dtype=batch["y"]["evecs"].dtype, device=self.device)

    def _nonfinite(self, what: str, pair: str, opt) -> None:
        opt.zero_grad(set_to_none=True)
        self._report_nonfinite(what, pair, self.global_step)

    def _report_nonfinite(self, what: str, pair: str, step: int, in_step: bool = True) -> None:
        self.n_skipped += 1
        self._skips_in_a_row += 1
        msg = f"non-finite {what} on pair {pair} at step {step}"
        if self.nonfinite_policy == "raise":
            raise NonFiniteError(msg + " (nonfinite_policy=raise)")
        if self._skips_in_a_row >= self.max_skips_in_a_row > 0:
            raise NonFiniteError(
                f"{msg}: {self._skips_in_a_row} non-finite steps in a row, stopping (every pair "
                "diverges: check the input features and scale, lower optim.lr, or raise "
                "max_skips_in_a_row); the weights are those of the last finite step"
            )
        log.warning("%s: step skipped, weights unchanged (%d skipped so far)", msg, self.n_skipped)
        if in_step:  # Lightning takes metrics from training steps, not from every hook
            self.log("train/skipped_steps", float(self.n_skipped), on_step=True, batch_size=1)

    def configure_optimizers(self):
        cfg = dict(self.optim_cfg)
        name = cfg.pop("name", "adam")
        if name != "adam":
            raise ConfigError(f"optim.name={name!r}; only adam is available")
        if self.deferred_check:  # only the fused kernel takes a device-side skip flag
            cfg["fused"] = True
        return torch.optim.Adam(self.parameters(), **cfg)

    # ------------------------------------------------------------- prediction
    @torch.no_grad()
    def predict_p2p(self, batch: dict, refine: str | None | bool = False) -> np.ndarray:
        """Pointwise map ``[m]`` (numpy int64) from shape x to shape y of a pair.

        Args:
            batch: a pair (``PairDataset`` item).
            refine: ``False``: the module's ``refine`` setting; else ``None`` | ``zoomout`` |
                ``mwp``.
        """
        refine = self.refine if refine is False else refine
        out, _, _, (evecs_x, evecs_y, evals_x, evals_y) = self(batch)
        C = out.C
        if refine == "zoomout":
            k_end = (batch["x"]["evecs"].shape[-1], batch["y"]["evecs"].shape[-1])
            k0 = min(int(self.zoomout_cfg.get("k_start", 32)), C.shape[-1])
            p2p, _ = zoomout(
                C[:k0, :k0],
                batch["x"]["evecs"][..., : k_end[0]],
                batch["y"]["evecs"][..., : k_end[1]],
                batch["x"]["mass"],
                step=int(self.zoomout_cfg.get("step", 1)),
            )
        elif refine == "mwp":
            p2p, _ = mwp_refine(C, evecs_x, evecs_y, batch["x"]["mass"], evals_x, evals_y)
        else:
            p2p = p2p_from_fmap(C, evecs_x, evecs_y)
        return p2p.cpu().numpy().astype(np.int64)

    # ------------------------------------------------------------- validation
    def validation_step(self, batch: dict, batch_idx: int):
        dm = getattr(self.trainer, "datamodule", None)
        if dm is None or dm.val_set is None:
            return None
        i, j = (int(t) for t in batch["index"])
        target = dm.full_set if self.partial else dm.val_set
        cx, cy = dm.val_set.pair_corres(i, target, j)
        p2p = self.predict_p2p(batch, refine=None)
        from rfmnet.metrics import pair_geodesic_errors

        oracle = target.oracle(j)
        err = pair_geodesic_errors(p2p, cx, cy, oracle, norm=getattr(oracle, "scale", 1.0))
        value = 100.0 * float(err.mean()) if len(err) else math.nan
        self._val_pairs = getattr(self, "_val_pairs", 0) + 1
        self.log("val/geo_err", value, on_epoch=True, prog_bar=True, batch_size=1)
        return value
