"""Match two shape files with a trained checkpoint: a pointwise map, its functional map, a
color-transfer figure and colored PLY files, in a fresh run folder.

    python match.py a.off b.ply                            # the pretrained checkpoint
    python match.py a.off b.off ckpt_path=outputs/train/.../checkpoints/last.ckpt
    python match.py src=a.off tgt=b.obj out=results/ab refine=zoomout
    python match.py a.off a.off ckpt_path=PATH             # a shape to itself (a sanity check)
"""

from __future__ import annotations

import os

# huge pages for torch's large CPU buffers (read at torch's first allocation, so set it before
# torch is imported): fewer page faults for the [m, n] soft map a step allocates
os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")

from pathlib import Path

import hydra
from omegaconf import DictConfig


@hydra.main(version_base="1.3", config_path="conf", config_name="match")
def main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    from rfmnet.cli.match import run_matching
    from rfmnet.runtime import clean_shutdown

    hc = HydraConfig.get()
    with clean_shutdown():  # SIGTERM / SIGINT end any worker processes too
        run_matching(cfg, Path(hc.runtime.output_dir))


if __name__ == "__main__":
    import sys

    from rfmnet.cli.argv import check_override_syntax
    from rfmnet.cli.match import positional_argv
    from rfmnet.errors import ConfigError

    try:
        sys.argv = positional_argv(sys.argv)  # python match.py SRC TGT -> src=SRC tgt=TGT
        check_override_syntax(sys.argv[1:], "match.py")
    except ConfigError as exc:
        sys.exit(f"match.py: {exc}")
    main()
