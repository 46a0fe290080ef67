"""Console hygiene for the Hydra entry points (``train.py``, ``eval.py``): every log line once.

Hydra's job logging puts a console and a file handler on the root logger. Importing ``lightning``
adds a second console handler of its own to the ``lightning`` logger (``INFO: ...`` on stderr),
and every Lightning record then reaches both: each line appeared twice. :class:`CliLogging`, a
Hydra callback listed under ``hydra.callbacks`` in ``conf/train.yaml`` and ``conf/eval.yaml``,
runs after Hydra has configured logging and before the job: it drops Lightning's own handlers,
so Lightning's records go once through Hydra's (console and ``<run dir>/<job>.log``). It also
drops two messages that say nothing about the run:

- Lightning's advertisement for ``litlogger`` (logged at every ``Trainer`` construction);
- Lightning's warning on every periodic checkpoint of a manual-optimization module (the
  checkpoint holds the state after the optimizer step, which is what a resume needs), and
  torch's deprecation of ``LeafSpec`` that Lightning's own code triggers.

Every record is made printable first (:class:`PrintableRecords`): a file name that is not UTF-8
would otherwise make the console and file handlers fail.

Outside Hydra (``run_training`` from Python) nothing changes: there Lightning's handler is the
only one. :func:`configure_cli_logging` does the same by hand.
"""

from __future__ import annotations

import logging
import warnings
from typing import Any

from hydra.experimental.callback import Callback

from rfmnet.text import printable

#: loggers that ``import lightning`` gives console handlers of their own
LIGHTNING_LOGGERS = ("lightning", "lightning.pytorch", "lightning.fabric")
#: loggers that Lightning's ``rank_zero_info`` writes to (whichever package was imported last)
RANK_ZERO_LOGGERS = (
    "lightning.pytorch.utilities.rank_zero",
    "lightning.fabric.utilities.rank_zero",
)
#: start of Lightning's litlogger advertisement
TIP_PREFIX = "💡 Tip: For seamless cloud logging"
#: warnings raised by library code about library code (regexes matched at the message start)
IGNORED_WARNINGS = (
    r"Using ModelCheckpoint with manual optimization and every_n_train_steps",
    r"`isinstance\(treespec, LeafSpec\)` is deprecated",
)


class PrintableRecords(logging.Filter):
    """Shows the bytes of a file name that are not UTF-8 as ``\\xNN`` in a record (a handler
    writing UTF-8 would fail on them), passes every record."""

    def filter(self, record: logging.LogRecord) -> bool:
        try:
            message = record.getMessage()
        except Exception:  # noqa: BLE001 - a malformed record: logging reports it itself
            return True
        clean = printable(message)
        if clean != message:
            record.msg, record.args = clean, None
        return True


class DropLightningTip(logging.Filter):
    """Drops Lightning's litlogger advertisement, passes every other record."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith(TIP_PREFIX)


def configure_cli_logging() -> None:
    """Every Lightning record once, through the root logger's handlers; no litlogger tip.

    Imports ``lightning`` (so that its handlers exist and can be removed). Idempotent; does
    nothing to Lightning's handlers while the root logger has none (they are then the only
    console output).
    """
    import lightning  # noqa: F401  (adds its handler to the "lightning" logger on import)
    import lightning.fabric  # noqa: F401
    import lightning.pytorch  # noqa: F401

    for handler in logging.getLogger().handlers:
        if not any(isinstance(f, PrintableRecords) for f in handler.filters):
            handler.addFilter(PrintableRecords())
    if logging.getLogger().handlers:
        for name in LIGHTNING_LOGGERS:
            logger = logging.getLogger(name)
            for handler in list(logger.handlers):
                logger.removeHandler(handler)
            logger.propagate = True
    for name in RANK_ZERO_LOGGERS:
        logger = logging.getLogger(name)
        if not any(isinstance(f, DropLightningTip) for f in logger.filters):
            logger.addFilter(DropLightningTip())
    for message in IGNORED_WARNINGS:
        warnings.filterwarnings("ignore", message=message)


class CliLogging(Callback):
    """Hydra callback: :func:`configure_cli_logging` at the start of every job."""

    def on_job_start(self, config: Any = None, **kwargs: Any) -> None:
        configure_cli_logging()
