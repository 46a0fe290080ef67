# python eval.py baseline=gt|zoomout data=...      (no model)
# python eval.py ckpt_path=PATH [data=...]         (a trained model)
# python eval.py baseline=untrained ckpt_path=PATH  (that model's network, randomly initialized)
# python eval.py ckpt_path=PATH refine=tta [tta.steps=N tta.scope=pair|set tta.then=zoomout]
defaults:
  - _self_
  - paths: default
  - data: humans

k: 128                  # eigenpairs (a checkpoint's own k wins)
baseline: null          # gt | zoomout | untrained (with ckpt_path); null with ckpt_path
ckpt_path: null
seed: 0                 # initialization of baseline=untrained (the training seed: its start)
orient: null            # search: turn the shapes about orient_axis by the best of orient_angles turns (lowest Eq. 7 loss) before mapping (xyz models)
orient_angles: 16
orient_frame: true      # with orient=search: turn the target too (the pair into the model's frame); false: the target as given
orient_points: 1000     # with orient=search: judge every (source turn, target turn) together on this many farthest points per shape; null: two stages on every vertex
orient_axis: z
refine: checkpoint      # checkpoint (the model's own) | null | zoomout | mwp | tta (test-time adaptation)
marginals: checkpoint   # Sinkhorn marginals: checkpoint (the model's own) | uniform | area (vertex areas)
tta:                    # refine=tta: fine-tune a copy of the model on each test pair with Eq. 7
  steps: 10             # Adam steps per pair (scope=pair) or in all (scope=set)
  lr: 1.0e-3
  scope: pair           # pair (a fresh copy per pair) | set (one copy adapted on all test pairs)
  then: null            # refinement after it: null | zoomout | mwp
  seed: 0               # order of the pairs with scope=set
  loss: null            # e.g. {w_orth: 1.0, w_bij: 1.0}: structural penalties added to Eq. 7 while adapting
  params: null          # adapt only these parameters (glob patterns), e.g. [backbone.last_linear.*]; null: all
method: null            # name in summary.json (default: baseline name or "rfmnet")
norm: sqrt_area         # sqrt_area | diameter
eval:
  rows: null            # score a seeded subset of this many ground-truth rows (quick looks); null: all
  rows_seed: 0          # seed of that subset (the same rows for every pair)
progress: true
zoomout:
  k_init: 30
  k_end: 128
  step: 1
  descriptors: [hks, wks]
  lambda_reg: 1.0e-3
save_maps: false        # write every predicted p2p map as .txt
n_color_pairs: 3        # color-transfer PNGs (trained models)
torch_threads: null     # null: all cores
flush_denormal: true    # flush float32 denormals to zero (x86: much faster on trained features)
matmul_precision: highest # highest | high (TF32 on GPU) | medium (bf16); Sinkhorn stays exact

hydra:
  callbacks:
    cli_logging:                # every Lightning log line once, no litlogger tip
      _target_: rfmnet.cli.hydra_logging.CliLogging
  run:
    dir: ${paths.output_dir}/eval/${data.name}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
