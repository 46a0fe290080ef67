csv:
  _target_: rfmnet.lit.csv_logger.ResumableCSVLogger  # a resume appends to metrics.csv
  save_dir: null             # null: the run dir
  name: csv
  version: ""
