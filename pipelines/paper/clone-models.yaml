# The paper's clone comparison (its Figure of test losses): LSTM vs Elman RNN vs residual network, each 3 layers,
# trained on the same CFD dataset with the same seed, compared by test loss on held-out gaits. The paper found
# LSTM < RNN < ResNet.
#   cargo wriggler run pipelines/paper/clone-models.yaml                 # CFD dataset ~42 min on 2 cores (cached after), then a few minutes
#   cargo wriggler query "SELECT model, test_loss, test_mse, cosine_similarity, net_force_relative_error FROM models"
# Full size (the paper's scale: hundreds of gaits, finer grid) with overrides, e.g.
#   -s dataset.sampling.samples=256 -s lstm.training.epochs=2000
name: clone-models
description: LSTM vs RNN vs ResNet clones of the IB-LBM surface forces, test loss on held-out gaits
seed: 0
include: dataset.yaml
steps:
  lstm:
    uses: model/lstm
    inputs:
      dataset: dataset.dataset
    config:
      layers: 3
      hidden: 128
  rnn:
    uses: model/rnn
    inputs:
      dataset: dataset.dataset
    config:
      layers: 3
      hidden: 128
  resnet:
    uses: model/resnet
    inputs:
      dataset: dataset.dataset
    config:
      layers: 3
      width: 256
      history: 3
  report:
    uses: analysis/clone-report
    inputs:
      models: [lstm.model, rnn.model, resnet.model]
    config:
      print: true
