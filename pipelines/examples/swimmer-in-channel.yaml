# A larva swimming along a channel between two no-slip walls 4 body lengths apart, 10 body lengths long,
# inside a refined patch that travels with it: 64 cells per body length around the larva, 32 in the rest of
# the channel. The patch moves through the fixed coarse lattice by whole coarse cells to keep the larva where
# it started in the patch (`domain.refined_patch.follow`). The larva starts 3 body lengths from the west wall,
# 1.7 from the south one, turned by -90 degrees so that it swims (tail first) along the channel. Measured: it
# swims 7.94 mm in 2 cycles, veering 35 degrees towards the north wall; the whole channel at 64 cells puts it
# 0.17 mm from there, in twice the time (README, "Scenes").
#   cargo wriggler run pipelines/examples/swimmer-in-channel.yaml
#   cargo wriggler run pipelines/examples/swimmer-in-channel.yaml -s steps.swim.config.domain.refined_patch=null   # the whole channel at 64
#   cargo wriggler query "SELECT body, time, x, y, heading FROM body_forces WHERE sample % 10 = 0 ORDER BY body, sample"
name: swimmer-in-channel
description: the larva gait in a channel 4 body lengths wide, 2 gait cycles, a refined patch following it
seed: 0
steps:
  swim:
    uses: solver/ib-lbm-scene
    config:
      reference: {length: 0.007, velocity: 0.1}
      fluid: {viscosity: 1.0e-6, density: 1000.0}
      domain:
        size: [0.07, 0.028]
        cells_per_length: 64
        edges: {west: wall, east: wall, south: wall, north: wall}
        refined_patch: {from: [0.0147, 0.0064], to: [0.0273, 0.0176], follow: larva}
      time: {duration: 0.4, max_lattice_speed: 0.04}
      sample: {interval: 0.05}
      bodies:
        - swimmer: {id: larva, position: [0.021, 0.012], heading: -1.5707963267948966}
