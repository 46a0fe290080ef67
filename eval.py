"""Evaluate a map on the test pairs of a dataset: mean geodesic error, per-pair CSV, summary JSON,
PCK plot.

    python eval.py baseline=gt data=faust_r          # ground-truth map (sanity check)
    python eval.py baseline=zoomout data=generic data.root=PATH data.name=NAME
    python eval.py ckpt_path=outputs/.../last.ckpt            # on the checkpoint's own test split
    python eval.py ckpt_path=outputs/.../last.ckpt data=scape_r
    python eval.py baseline=untrained ckpt_path=outputs/.../last.ckpt   # its random init
"""

from __future__ import annotations

import os

# huge pages for torch's large CPU buffers (read at torch's first allocation, so set it before
# torch is imported): fewer page faults for the [m, n] soft map a step allocates
os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")

import logging
from pathlib import Path

import hydra
from omegaconf import DictConfig

log = logging.getLogger("eval")


@hydra.main(version_base="1.3", config_path="conf", config_name="eval")
def main(cfg: DictConfig) -> dict:
    from hydra.core.hydra_config import HydraConfig

    from rfmnet.cli.evaluate import run_evaluation

    hc = HydraConfig.get()
    from rfmnet.runtime import clean_shutdown

    with clean_shutdown():  # SIGTERM / SIGINT end the preprocessing workers too
        return run_evaluation(cfg, Path(hc.runtime.output_dir), overrides=list(hc.overrides.task))


if __name__ == "__main__":
    import sys

    from rfmnet.cli.argv import check_override_syntax
    from rfmnet.errors import ConfigError

    try:
        check_override_syntax(sys.argv[1:], "eval.py")
    except ConfigError as exc:
        sys.exit(str(exc))
    main()
