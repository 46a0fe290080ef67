seed: 0
k: 128
ckpt_path: null
test_after_fit: true
nonfinite_policy: skip
max_skips_in_a_row: 50
nonfinite_check: auto
refine: null
zoomout:
  k_start: 32
  step: 1
torch_threads: 1
flush_denormal: true
matmul_precision: highest
paths:
  data_dir: /work/main/data
  cache_dir: ${oc.env:RFMNET_CACHE,default}
  output_dir: /work/main/outputs_aug
data:
  _target_: rfmnet.data.datamodule.ShapePairDataModule
  name: HUMANS
  root: ${paths.data_dir}
  train_split: auto
  test_split: auto
  val_split: auto
  val_fraction: 0.1
  test_name: null
  test_root: null
  full_name: null
  full_split: all
  pairs: all
  include_self: false
  feature: ${oc.select:backbone.input_features,hks}
  k: ${oc.select:k,128}
  preprocess:
    k: ${oc.select:k,128}
    components: error
    gradients: true
    shot: false
    shot_radius: 0.06
    cloud_neighbors: 30
    cloud_gradient: knn
    noise: 0.0
    noise_seed: 0
    as_cloud: false
  geodesic_method: heat
  cache_dir: ${paths.cache_dir}
  n_workers: null
  num_workers: 0
  max_val_pairs: 20
  max_test_pairs: null
  max_train_pairs: null
  cloud_augment: 0.5
  cloud_copies: 1
  seed: 0
  progress: true
  generate: humans
  humans:
    vertices: null
    variants: true
backbone:
  name: diffusionnet
  input_features: hks
  out_channels: 256
  width: 128
  n_blocks: 4
  mlp_hidden:
  - 128
  - 128
  dropout: 0.5
  with_gradient_features: true
  with_gradient_rotations: true
loss:
  name: unsup
  w_orth: 0.0
  w_bij: 0.0
  w_lap: 0.0
  w_desc: 0.0
fmap:
  name: wavelet
  sigma: 0.1
  n_iter: 10
  n_scales: 5
  include_scaling: true
  mode: dense
optim:
  name: adam
  lr: 0.001
  weight_decay: 0.0
trainer:
  _target_: lightning.pytorch.Trainer
  accelerator: auto
  devices: 1
  max_epochs: -1
  max_steps: 1000
  val_check_interval: 250
  check_val_every_n_epoch: null
  num_sanity_val_steps: 0
  log_every_n_steps: 1
  gradient_clip_val: null
  deterministic: false
  precision: 32-true
  enable_progress_bar: true
  default_root_dir: ${paths.output_dir}
callbacks:
  checkpoint:
    _target_: lightning.pytorch.callbacks.ModelCheckpoint
    dirpath: null
    filename: step{step}-val{val/geo_err:.2f}
    auto_insert_metric_name: false
    monitor: val/geo_err
    mode: min
    save_top_k: 1
    save_last: false
  lr_monitor:
    _target_: lightning.pytorch.callbacks.LearningRateMonitor
    logging_interval: step
  periodic:
    _target_: lightning.pytorch.callbacks.ModelCheckpoint
    dirpath: null
    every_n_train_steps: 100
    save_top_k: 0
    save_last: true
    enable_version_counter: false
logger:
  csv:
    _target_: rfmnet.lit.csv_logger.ResumableCSVLogger
    save_dir: null
    name: csv
    version: ''
