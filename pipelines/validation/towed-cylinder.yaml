# Validation ladder, rung 4: the Galilean check of a moving immersed body.
#   cargo wriggler run pipelines/validation/towed-cylinder.yaml
name: validation-towed-cylinder
description: >-
  Cylinder towed at -U through fluid at rest against fluid at +U past the fixed cylinder, same periodic box of
  8x4 diameters at D = 20 cells (160x80 nodes), Re 30, 4 D/U each; mean drag over the second half must agree
  within 3%; about a second
seed: 0
steps:
  check:
    uses: analysis/lbm-validation
    description: report under runs/<run>/reports/check.md, rows in the `validation` table
    config:
      case: towed-cylinder
      cells_per_diameter: 20
      reynolds: 30
      velocity: 0.04
      domain: [8, 4]
      duration: 4
      tolerance: 0.03
