# The clone-vs-cfd comparison for an ensemble: the same LSTM clone trained with five seeds, stepped as one
# solver/surrogate whose forces are the mean of the five networks' each frame. The training seed alone moves a
# single clone's third-cycle error by more than the settings compared (README); averaging the members averages
# that out, at one network evaluation per member and frame.
#   cargo wriggler run pipelines/paper/clone-ensemble.yaml
# The members share one block of settings (a YAML anchor): an override such as
# `-s steps.lstm.config.training.epochs=...` changes the first member only, so give each member's. At the
# 480-gait size of clone-vs-cfd.yaml (the members' settings below are the ones measured best there; the first
# member is that pipeline's clone with them, the others its `-s steps.lstm.seed=N` runs, so all five come from
# the cache after those):
#   cargo wriggler run pipelines/paper/clone-ensemble.yaml -s steps.dataset.config.sampling.samples=160 \
#     -s steps.dataset.config.sampling.batches=3
# Measured (93 test gaits): displacement error 2.7% in the first cycle and 4.2% in the third (69 of 93 within
# 5%), against 5.1% to 7.3% for the members alone; one rollout 483x faster than the CFD (a member alone: 1617x).
# For fewer members, drop steps and their references in `compare.inputs.model`.
name: clone-ensemble
description: an ensemble of five seeds of the LSTM clone as solver/surrogate vs solver/ib-lbm on held-out gaits
seed: 0
include: dataset.yaml
steps:
  lstm:
    uses: model/lstm
    inputs:
      dataset: dataset.dataset
    config: &member
      layers: 3
      hidden: 128
      training:
        epochs: 150
        batch_size: 8
        learning_rate: 0.002
        learning_rate_decay: 0.5
        decay_patience: 8
        patience: 40
        tbptt: 0
        mirror: true
        loss:
          drift: 30
  lstm_seed1:
    uses: model/lstm
    seed: 1
    inputs:
      dataset: dataset.dataset
    config: *member
  lstm_seed2:
    uses: model/lstm
    seed: 2
    inputs:
      dataset: dataset.dataset
    config: *member
  lstm_seed3:
    uses: model/lstm
    seed: 3
    inputs:
      dataset: dataset.dataset
    config: *member
  lstm_seed4:
    uses: model/lstm
    seed: 4
    inputs:
      dataset: dataset.dataset
    config: *member
  compare:
    uses: analysis/clone-vs-cfd
    inputs:
      model: [lstm.model, lstm_seed1.model, lstm_seed2.model, lstm_seed3.model, lstm_seed4.model]
    config:
      cycles: 3
      tolerance: 0.05
