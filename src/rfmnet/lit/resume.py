"""A resumed run is the same run: the training order and the random states travel in checkpoints.

Two states travel in every checkpoint:

- the training order: the data module's ``EpochSampler`` (its pass and the pairs consumed in
  it, counted here) is saved by its loader, which Lightning restores just before iterating
  again, so the resumed run skips exactly the consumed pairs (Lightning restarts a mid-epoch
  loader from the beginning otherwise: with 1,000 steps in one epoch every resume is
  mid-epoch);
- ``ResumeState`` (a Lightning callback): the torch (CPU and CUDA), numpy and python random
  states at the moment of the save, put back just before the first training step after the
  resume (after the loaders' iterators exist, the last thing that could draw from them).

With both, a CPU run killed and resumed gives the loss of the uninterrupted run at every step
(``tests/test_reliability.py``).
"""

from __future__ import annotations

import random
from typing import Any

import lightning as L
import numpy as np
import torch


class ResumeState(L.Callback):
    """Restores the random states and counts the training pairs consumed (see module)."""

    def __init__(self) -> None:
        self._rng_pending: dict[str, Any] | None = None

    def state_dict(self) -> dict[str, Any]:
        return {"rng": _rng_states()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._rng_pending = state_dict.get("rng")

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx: int) -> None:
        # the first step after a restore: the loaders' iterators exist by now
        pending, self._rng_pending = self._rng_pending, None
        if pending is not None:
            _set_rng_states(pending)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx: int) -> None:
        sampler = getattr(getattr(trainer, "datamodule", None), "train_sampler", None)
        if sampler is not None:  # consumed, not prefetched: what a resume must skip
            sampler.consumed += 1


def _rng_states() -> dict[str, Any]:
    name, keys, pos, has_gauss, gauss = np.random.get_state()  # noqa: NPY002 (legacy RNG)
    states: dict[str, Any] = {  # tensors and plain values: loadable with weights_only
        "torch": torch.get_rng_state(),
        "numpy": [name, torch.from_numpy(keys.astype(np.int64)), pos, has_gauss, gauss],
        "python": random.getstate(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def _set_rng_states(states: dict[str, Any]) -> None:
    torch.set_rng_state(states["torch"])
    name, keys, pos, has_gauss, gauss = states["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, gauss))  # noqa: NPY002
    random.setstate(states["python"])
    if "cuda" in states and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])
