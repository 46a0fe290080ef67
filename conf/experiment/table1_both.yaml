# @package _global_
# Table 1, trained on both: FAUST_r (first 80) and SCAPE_r (first 51), pairs within each set,
# validation held out of each; the run's own test is FAUST_r (last 20), SCAPE_r's test split is
# never trained on: test it with `eval.py ckpt_path=CKPT data.test_name=SCAPE_r
# data.test_split=last:20`.
defaults:
  - override /data: faust_r
data:
  train_also:
    - name: SCAPE_r
      train_split: first:51
      test_split: last:20
