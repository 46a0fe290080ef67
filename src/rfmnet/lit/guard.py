"""The non-finite guard of a training step: a NaN/Inf loss or gradient never reaches the weights.

The step is skipped (or raises :class:`NonFiniteError`, ``policy="raise"``) and the pair's names
are logged. Two ways to check (``check``): ``eager`` reads the flag on the host before stepping (a
host sync: free on CPU); ``deferred`` never waits inside the step: the flag stays on the device
and goes to a fused Adam as ``found_inf`` (the kernel leaves weights, moments and step counts
untouched when it is set), and the host reads it one step later, once the next step's work is
queued, to log the pair or raise. ``auto`` (default): deferred on a GPU, eager on CPU. Deferred
steps count toward ``max_steps`` even when skipped.

Under DDP every rank skips a step together (the flags are reduced over the ranks), or the
gradient all-reduce of the others would wait forever.

Usage in a LightningModule with manual optimization::

    self.guard = NonFiniteGuard("skip", "auto", max_skips_in_a_row=50)
    ...
    if not self.guard.step(self, self.optimizers(), loss, pair="x -> y"):
        return None  # skipped on the host: nothing to log
"""

from __future__ import annotations

import logging

import lightning as L
import torch

from rfmnet.errors import ConfigError

log = logging.getLogger(__name__)

NONFINITE_POLICIES = ("skip", "raise")
NONFINITE_CHECKS = ("auto", "eager", "deferred")


class NonFiniteError(FloatingPointError):
    """A NaN/Inf loss or gradient under ``nonfinite_policy=raise``, or too many in a row."""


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


def _reduce(module: L.LightningModule | None, value: torch.Tensor, op: str) -> torch.Tensor:
    """``value`` reduced over the DDP ranks (unchanged in a single process or with no module)."""
    trainer = getattr(module, "_trainer", None)
    if trainer is not None and trainer.world_size > 1:
        return trainer.strategy.reduce(value, reduce_op=op)
    return value


class NonFiniteGuard:
    """Backward and optimizer step of a loss, unless the loss or a gradient is non-finite.

    Args:
        policy: ``skip`` (log the pair, leave the weights) | ``raise``.
        check: ``auto`` | ``eager`` | ``deferred`` (see the module docstring).
        max_skips_in_a_row: this many non-finite steps in a row raise :class:`NonFiniteError`
            (the data or the settings are broken, and with the eager check skipped steps would
            repeat forever: they do not count toward ``max_steps``); ``0``: never.

    Attributes:
        n_skipped: steps skipped so far.

    Raises:
        ConfigError: unknown policy or check.
    """

    def __init__(self, policy: str = "skip", check: str = "auto", max_skips_in_a_row: int = 50):
        if policy not in NONFINITE_POLICIES:
            raise ConfigError(f"nonfinite_policy={policy!r}; use one of {NONFINITE_POLICIES}")
        if check not in NONFINITE_CHECKS:
            raise ConfigError(f"nonfinite_check={check!r}; use one of {NONFINITE_CHECKS}")
        self.policy, self.check = policy, check
        self.max_skips_in_a_row = int(max_skips_in_a_row)
        self.n_skipped = 0
        self._skips_in_a_row = 0
        self._pending: _PendingFlag | None = None  # the last deferred step's flag, unread

    # ------------------------------------------------------------------ set-up
    def deferred(self, device: torch.device) -> bool:
        """Whether non-finite steps are detected on the device (see the module docstring)."""
        if self.check == "auto":
            return device.type == "cuda"
        return self.check == "deferred"

    def optimizer_options(self, device: torch.device) -> dict:
        """Extra optimizer arguments: only the fused kernel takes a device-side skip flag."""
        return {"fused": True} if self.deferred(device) else {}

    def prepare_optimizers(self, optimizers: list, device: torch.device) -> None:
        """At the start of training: the optimizer state of a resumed eager run brings its own
        (non-fused) flags; the deferred check needs the fused kernel."""
        if self.deferred(device):
            for opt in optimizers:
                for group in opt.param_groups:
                    group["fused"], group["foreach"] = True, False

    # ------------------------------------------------------------------ the step
    def step(self, module: L.LightningModule, opt, loss: torch.Tensor, pair: str) -> bool:
        """Backward of ``loss`` and a step of ``opt`` (a Lightning optimizer), guarded.

        Args:
            module: the LightningModule (``manual_backward``, its parameters, ``log``).
            opt: ``module.optimizers()``.
            loss: the scalar loss of the step.
            pair: the pair's names, for the messages.

        Returns:
            ``False`` when the eager check skipped the step (nothing to log); ``True`` otherwise
            (with the deferred check the device may still skip it, reported one step later).
        """
        if self.deferred(module.device):
            self._deferred_step(module, opt, loss, pair)
            return True
        return self._eager_step(module, opt, loss, pair)

    def _eager_step(self, module: L.LightningModule, opt, loss: torch.Tensor, pair: str) -> bool:
        """Backward and Adam step unless the loss or a gradient is non-finite (host checks)."""
        params = list(module.parameters())
        step = module.global_step
        return self._checked_step(module, opt, loss, pair, step, module.manual_backward, params)

    def step_plain(
        self, loss: torch.Tensor, opt: torch.optim.Optimizer, params: list, pair: str, step: int
    ) -> bool:
        """The eager step without a Trainer (test-time adaptation): ``loss.backward()`` and a
        step of the plain optimizer ``opt`` over ``params``, with the same checks.

        Returns:
            Whether the weights were updated.
        """
        return self._checked_step(None, opt, loss, pair, step, torch.Tensor.backward, params)

    def _checked_step(self, module, opt, loss, pair: str, step: int, backward, params) -> bool:
        """``backward(loss)`` and ``opt.step()`` unless the loss or a gradient is non-finite."""
        if not self._all_finite(module, loss):
            self._skip(module, opt, "loss", pair, step)
            return False
        opt.zero_grad(set_to_none=True)
        backward(loss)
        grads = [p.grad for p in params if p.grad is not None]
        if grads and not self._all_finite(
            module, torch.stack([g.abs().amax() for g in grads]).amax()
        ):
            self._skip(module, opt, "gradient", pair, step)
            return False
        opt.step()
        self._skips_in_a_row = 0
        return True

    def _deferred_step(self, module: L.LightningModule, opt, loss: torch.Tensor, pair: str) -> None:
        """Backward and a fused Adam step that the device skips when the flag is set."""
        opt.zero_grad(set_to_none=True)
        module.manual_backward(loss)
        grads = [p.grad for p in module.parameters() if p.grad is not None]
        values = [loss.detach().reshape(1)] + [g.abs().amax().reshape(1) for g in grads]
        flag = (~torch.isfinite(torch.cat(values))).any().float()
        flag = _reduce(module, flag, "max")  # skip on every rank
        self.resolve_pending(module, in_step=True)  # the previous step's work is done
        self._pending = _PendingFlag(flag, pair, module.global_step)
        inner = opt.optimizer
        inner.found_inf = flag
        try:
            opt.step()
        finally:
            del inner.found_inf

    def resolve_pending(self, module: L.LightningModule, in_step: bool = False) -> None:
        """Read the last deferred step's flag: log (or raise for) a skipped step."""
        pending, self._pending = self._pending, None
        if pending is not None and pending.is_set():
            self._report(module, "loss or gradient", pending.pair, pending.step, in_step)
        elif pending is not None:
            self._skips_in_a_row = 0

    # ------------------------------------------------------------------ reports
    @staticmethod
    def _all_finite(module: L.LightningModule | None, value: torch.Tensor) -> bool:
        """``value`` is finite on every process."""
        finite = torch.isfinite(value.detach()).float()
        return bool(_reduce(module, finite, "min"))

    def _skip(self, module: L.LightningModule | None, opt, what: str, pair: str, step: int) -> None:
        opt.zero_grad(set_to_none=True)
        self._report(module, what, pair, step)

    def _report(
        self,
        module: L.LightningModule | None,
        what: str,
        pair: str,
        step: int,
        in_step: bool = True,
    ) -> None:
        self.n_skipped += 1
        self._skips_in_a_row += 1
        msg = f"non-finite {what} on pair {pair} at step {step}"
        if self.policy == "raise":
            raise NonFiniteError(msg + " (nonfinite_policy=raise)")
        if self._skips_in_a_row >= self.max_skips_in_a_row > 0:
            raise NonFiniteError(
                f"{msg}: {self._skips_in_a_row} non-finite steps in a row, stopping (every pair "
                "diverges: check the input features and scale, lower optim.lr, or raise "
                "max_skips_in_a_row); the weights are those of the last finite step"
            )
        log.warning("%s: step skipped, weights unchanged (%d skipped so far)", msg, self.n_skipped)
        if in_step and module is not None:  # Lightning takes metrics from training steps only
            module.log("train/skipped_steps", float(self.n_skipped), on_step=True, batch_size=1)
