# Validation ladder, rung 3: Schaefer-Turek DFG 2D-1 (steady flow past a cylinder in a channel, Re = 20).
#   cargo wriggler run pipelines/validation/dfg-2d-1.yaml
#   cargo wriggler run pipelines/validation/dfg-2d-1.yaml -s 'check.cells_per_diameter=[10,20,40,80]'
#   cargo wriggler query 'SELECT step, quantity, resolution, value, reference, relative_error, within FROM validation'
name: validation-dfg-2d-1
description: >-
  DFG 2D-1 with a fixed immersed-boundary cylinder at D = 10, 20 and 40 lattice cells (220x41, 440x82, 880x164
  nodes), to steady state; C_D, C_L and the pressure drop against Schaefer & Turek (1996), plus the Richardson
  extrapolation of C_D; then the same with the markers retracted half a lattice spacing inside the surface,
  which offsets the kernel's outward smearing; about 4 minutes on 2 cores (most of it D = 40)
seed: 0
steps:
  check:
    uses: analysis/lbm-validation
    description: markers on the true surface; report under runs/<run>/reports/check.md
    config:
      case: dfg-2d-1
      cells_per_diameter: [10, 20, 40]
      max_velocity: 0.075
      tolerance: 1.0e-5
      max_time: 150
  retracted:
    uses: analysis/lbm-validation
    description: markers 0.5 lattice spacings inside the surface (effective-diameter correction)
    config:
      case: dfg-2d-1
      cells_per_diameter: [10, 20, 40]
      max_velocity: 0.075
      tolerance: 1.0e-5
      max_time: 150
      ib:
        retraction: 0.5
