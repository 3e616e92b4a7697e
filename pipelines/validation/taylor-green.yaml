# Validation ladder, rung 1: the decaying Taylor-Green vortex in a periodic box.
#   cargo wriggler run pipelines/validation/taylor-green.yaml
#   cargo wriggler run pipelines/validation/taylor-green.yaml -s check.tau=0.6,1.0 --multirun
name: validation-taylor-green
description: >-
  Taylor-Green vortex on periodic 32x32, 64x64 and 128x128 lattices (TRT, tau 0.8, Re 10, diffusive scaling), L2
  velocity error after half a decay time and the observed order (expected 2, accepted 1.8-2.2); about a second
seed: 0
steps:
  check:
    uses: analysis/lbm-validation
    description: report under runs/<run>/reports/check.md, rows in the `validation` table
    config:
      case: taylor-green
      resolutions: [32, 64, 128]
      tau: 0.8
      reynolds: 10
      decay_fraction: 0.5
