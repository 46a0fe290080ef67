# Keys shared by every dataset config (each key is a ShapePairDataModule argument, except
# `generate`). Named configs override only what differs.
_target_: rfmnet.data.datamodule.ShapePairDataModule
name: ???
root: ${paths.data_dir}
train_split: auto
test_split: auto
val_split: auto            # auto: val.txt, else holdout | holdout | none (paper: keep the last) | a split spec
val_fraction: 0.1          # holdout: this share of the training shapes (seeded), not trained on
test_name: null
test_root: null
full_name: null
full_split: all
pairs: all
include_self: false
test_in_train: false       # true: test shapes may be trained on (an unsupervised protocol on every shape, TOSCA_r's)
train_also: null           # more datasets to train on: a list of {name, train_split, test_split[, root, val_split]} (experiment=table1_both)
feature: ${oc.select:backbone.input_features,hks}   # the backbone's input descriptor
k: ${oc.select:k,128}              # the run's k (train.yaml / eval.yaml)
preprocess:
  k: ${oc.select:k,128}
  components: error        # error | largest | keep (several connected components)
  gradients: true
  shot: false
  shot_radius: 0.06
  cloud_neighbors: 30
  cloud_gradient: knn      # point-cloud gradient edges: knn (DiffusionNet) | ring (local Delaunay 1-ring)
  mesh_normals: unit       # mesh vertex normals: unit (DiffusionNet: face normals normalized, then summed) | area
  noise: 0.0               # robustness: Gaussian vertex noise, fraction of sqrt(area)
  noise_seed: 0
  as_cloud: false          # robustness: drop the faces (point-cloud shapes)
geodesic_method: heat      # when dist/*.mat is absent
cache_dir: ${paths.cache_dir}
n_workers: null            # preprocessing processes (null: all cores)
num_workers: 0             # DataLoader workers
max_val_pairs: 20         # validation pairs (seeded sample of the validation split's pairs)
max_test_pairs: null
max_train_pairs: null
cloud_augment: 0.0         # training: probability that a pair's shape is swapped for a cloud resampled from it
cloud_copies: 1            # cloud twins per training shape
cloud_scan: null           # make the twins scan-like: true (missing patches, noise of the scan benchmark) or a dict of ScanConfig fields
rotate_augment: null       # training, xyz inputs: turn each shape of a pair by a random angle about this axis (x | y | z; so3: any rotation)
rotate_pairs: each         # each: every shape of a pair its own turn; together: one turn for both (the pair stays aligned)
test_rotate: null          # robustness: turn every test shape by this many degrees about test_rotate_axis, or random (each shape its own angle)
test_rotate_axis: z        # the embedded humans stand along z (FAUST's frame: y, check your data)
seed: 0
progress: true
generate: null             # "humans": generate the embedded dataset when it is absent
