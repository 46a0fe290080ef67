# python match.py SRC TGT [ckpt_path=PATH|pretrained|pretrained_scan] [out=DIR] [refine=zoomout|tta]
# (or src=SRC tgt=TGT): match two shape files (OFF/PLY/OBJ, meshes or point clouds)
defaults:
  - _self_
  - paths: default

src: ???                # source shape file
tgt: ???                # target shape file (may be the source file)
ckpt_path: pretrained   # a checkpoint of train.py, or "pretrained" | "pretrained_scan" (rfmnet/pretrained)
out: null               # results folder (new or empty); null: the run dir (hydra.run.dir),
                        # which keeps Hydra's match.log and .hydra/ either way
refine: null            # null | zoomout | mwp: refinement of the pointwise map;
                        # tta: adapt a copy of the model to the pair first (then: tta.then)
up: z                   # the axis both shapes stand along (x | y | z | -x | -y | -z): turned to z, the
                        # training bodies' up, for models on xyz (pretrained_scan); FAUST's frame: y
orient: null            # search: turn the shapes about orient_axis (after up) by the best of orient_angles turns
orient_angles: 16       # (lowest Eq. 7 loss) before mapping: shapes facing different ways, for models on xyz
orient_frame: true      # with orient=search: turn the target too (the pair into the model's frame); false: as given
orient_points: 1000     # with orient=search: every (source turn, target turn) judged together on this many
                        # farthest points per shape; null: the source first, then both, on every vertex
orient_axis: z
marginals: checkpoint   # Sinkhorn marginals: checkpoint (the model's own) | uniform | area (vertex areas)
tta:                    # refine=tta: Adam steps on the pair with Eq. 7 (the checkpoint stays)
  steps: 10
  lr: 1.0e-3
  scope: pair           # match.py adapts on its one pair
  then: null            # refinement after it: null | zoomout | mwp
  seed: 0
  loss: null            # e.g. {w_orth: 1.0, w_bij: 1.0}: structural penalties added to Eq. 7 while adapting
  params: null          # adapt only these parameters (glob patterns), e.g. [backbone.last_linear.*]; null: all
zoomout:                # with refine=zoomout (null: the checkpoint's zoomout settings)
  k_start: null
  step: null
data:
  preprocess:
    components: null    # error | largest | keep (several components); null: the checkpoint's
cache_dir: ${paths.cache_dir}   # operator cache ("default": ~/.cache/rfmnet/operators; null: none)
torch_threads: null     # null: all cores
flush_denormal: true    # flush float32 denormals to zero (x86: much faster on trained features)
matmul_precision: highest # highest | high (TF32 on GPU) | medium (bf16); Sinkhorn stays exact

hydra:
  callbacks:
    cli_logging:                # every Lightning log line once, no litlogger tip
      _target_: rfmnet.cli.hydra_logging.CliLogging
  run:
    dir: ${paths.output_dir}/match/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
