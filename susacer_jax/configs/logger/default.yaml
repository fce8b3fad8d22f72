progress: true          # progress on the console: a bar on a terminal, one plain line per evaluation otherwise
tensorboard: true       # TensorBoard scalars in RUN_DIR/tensorboard/ (beside evaluations.csv and metrics.csv)
