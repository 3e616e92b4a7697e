# A CFD clone in seconds: a small LSTM trained on the committed dataset (datasets/larva-small, 5 training gaits
# from the IB-LBM), then the larva swimming with it as the solver. Too little data for an accurate clone (see
# pipelines/paper/ for the real experiments); this shows the plumbing and serves the tests.
#   cargo wriggler run pipelines/examples/clone-quick.yaml
#   cargo wriggler query "SELECT solver, status, frames, displacement FROM rollouts WHERE solver = 'solver/surrogate'"
name: clone-quick
description: small LSTM clone on datasets/larva-small, then a surrogate rollout
seed: 0
steps:
  gait:
    uses: gait/parametric
  lstm:
    uses: model/lstm
    config:
      dataset: datasets/larva-small
      layers: 1
      hidden: 32
      training:
        epochs: 20
        device: cpu
  swim:
    uses: solver/surrogate
    inputs:
      gait: gait.gait
      model: lstm.model
    config:
      cycles: 2
  summary:
    uses: analysis/summary
    inputs:
      rollouts: swim.rollouts
