# Distillation in seconds: a small LSTM (the teacher) trained on the committed dataset answers new gaits as a
# solver/surrogate (a `dataset/cfd-sweep` whose solver gets the model from its `model` input), and a second
# LSTM (the student) trains on the committed dataset's training gaits plus all of those answers (its
# `more_training` input). pipelines/paper/clone-distilled.yaml is the real experiment.
#   cargo wriggler run pipelines/examples/distil-quick.yaml
#   cargo wriggler query "SELECT step, epochs, test_loss FROM models"
name: distil-quick
description: a small LSTM's answers to new gaits, then a second LSTM trained on them and the committed dataset
seed: 0
steps:
  gait:
    uses: gait/parametric
  teacher:
    uses: model/lstm
    config:
      dataset: datasets/larva-small
      layers: 1
      hidden: 16
      training:
        epochs: 3
        device: cpu
  answers:
    uses: dataset/cfd-sweep
    inputs:
      gait: gait.gait
      model: teacher.model
    config:
      sampling:
        method: latin_hypercube
        samples: 3
        relative_range: 0.05
      split:
        validation: 0
        test: 0
      cycles: 1
      solver:
        uses: solver/surrogate
  student:
    uses: model/lstm
    inputs:
      more_training: answers.dataset
    config:
      dataset: datasets/larva-small
      layers: 1
      hidden: 16
      training:
        epochs: 3
        device: cpu
