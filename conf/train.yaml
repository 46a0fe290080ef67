# python train.py [backbone=diffusionnet|resmlp] [fmap=wavelet|ot|lstsq] [loss=unsup|fmap_sup|fmnet_sup]
#                 [data=humans|faust_r|scape_r|...|generic] [experiment=...] [debug=fdr]
defaults:
  - _self_
  - paths: default
  - data: humans
  - backbone: diffusionnet
  - loss: unsup                 # before fmap: fmap=lstsq picks its loss (fmap_sup) unless loss= is given
  - fmap: wavelet
  - optim: adam                # adam | adamw | sgd
  - trainer: default
  - callbacks: default
  - logger: csv
  - experiment: null
  - sweep: null
  - launcher: null
  - debug: null

seed: 0
k: 128                          # eigenpairs used by the functional map
ckpt_path: null                 # resume: a checkpoint path, or "last" (this run dir's last.ckpt)
init_from: null                 # fine-tune: start a new run from a checkpoint's weights (or "pretrained", "pretrained_scan")
test_after_fit: true            # evaluate the best checkpoint on the test pairs when done
nonfinite_policy: skip          # skip | raise: what a NaN/Inf loss or gradient does
max_skips_in_a_row: 50          # that many skipped steps in a row stop the run (broken data)
nonfinite_check: auto           # auto | eager | deferred: deferred (no host sync) is auto on GPU
refine: null                    # test-time refinement: null | zoomout | mwp
zoomout:                        # with refine=zoomout: start size and step up to k
  k_start: 32
  step: 1
torch_threads: null             # null: all cores
flush_denormal: true            # flush float32 denormals to zero (x86: up to 3x faster steps)
matmul_precision: highest       # highest | high (TF32 on GPU) | medium (bf16); Sinkhorn stays exact

hydra:
  callbacks:
    cli_logging:                # every Lightning log line once, no litlogger tip
      _target_: rfmnet.cli.hydra_logging.CliLogging
  run:
    dir: ${paths.output_dir}/train/${data.name}/${backbone.name}-${fmap.name}-${loss.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.override_dirname}
  job:
    chdir: false
