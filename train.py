"""Train a deep functional map model.

python train.py                                   # DiffusionNet + wavelet fmap, embedded data
python train.py backbone=diffusionnet fmap=wavelet data=faust_r trainer=gpu
python train.py -m sweep=k_study                  # a multirun sweep
python train.py hydra.run.dir=RUN ckpt_path=last  # resume a killed run
"""

from __future__ import annotations

import os

# huge pages for torch's large CPU buffers (read at torch's first allocation, so set it before
# torch is imported): fewer page faults for the [m, n] soft map a step allocates
os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")

from pathlib import Path

import hydra
from omegaconf import DictConfig


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    from hydra.core.hydra_config import HydraConfig

    from rfmnet.cli.train import run_training
    from rfmnet.runtime import clean_shutdown

    hc = HydraConfig.get()
    with clean_shutdown():  # SIGTERM / SIGINT end the preprocessing workers too
        result = run_training(cfg, Path(hc.runtime.output_dir), overrides=list(hc.overrides.task))
    test = result.get("test")
    return None if test is None else float(test["geo_err_mean"])


if __name__ == "__main__":
    import sys

    from rfmnet.cli.argv import check_override_syntax
    from rfmnet.cli.train import resume_argv
    from rfmnet.errors import ConfigError

    try:
        check_override_syntax(sys.argv[1:], "train.py")
    except ConfigError as exc:
        sys.exit(str(exc))
    sys.argv = resume_argv(sys.argv)  # a resume runs in its run dir, keeps its .hydra files
    main()
