# Validation ladder, rung 2: the body-force-driven channel between halfway bounce-back walls.
#   cargo wriggler run pipelines/validation/poiseuille.yaml
name: validation-poiseuille
description: >-
  Poiseuille channel of 32 nodes (H = 32 between halfway walls), TRT magic 3/16 (exact to round-off, accepted below
  1e-10) and BGK (tau-dependent wall slip) at tau 0.6, 0.8, 1.0 and 1.5; a few seconds
seed: 0
steps:
  check:
    uses: analysis/lbm-validation
    description: report under runs/<run>/reports/check.md, rows in the `validation` table
    config:
      case: poiseuille
      ny: 32
      taus: [0.6, 0.8, 1.0, 1.5]
      magic: 0.1875
      max_velocity: 0.05
