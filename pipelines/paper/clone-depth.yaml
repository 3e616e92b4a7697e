# The paper's depth study: LSTM clones of 1 to 8 layers on the same dataset (the paper found depths 1-2 worse and
# 3 and more alike, and chose 3). One run per depth; each run's report covers every depth trained so far.
#   cargo wriggler run pipelines/paper/clone-depth.yaml --multirun       # ~10 min on 2 cores after the dataset
#   cargo wriggler query "SELECT layers, test_loss, net_force_relative_error FROM models WHERE run LIKE 'clone-depth-%' ORDER BY layers"
# Small by default (64 hidden units, at most 150 epochs); full size: the dataset overrides of clone-models.yaml,
# and e.g. -s lstm.hidden=256 -s lstm.training.epochs=2000 -s lstm.training.patience=200
name: clone-depth
description: LSTM clone depth 1..8, test loss on held-out gaits
seed: 0
sweep:
  steps.lstm.config.layers: "range(1, 9)"
include: dataset.yaml
steps:
  lstm:
    uses: model/lstm
    inputs:
      dataset: dataset.dataset
    config:
      hidden: 64
      training:
        epochs: 150
        patience: 30
  report:
    uses: analysis/clone-report
    inputs:
      models: [lstm.model]
    config:
      pipeline: clone-depth
      print: true
