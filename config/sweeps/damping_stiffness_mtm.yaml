# Overshoot and settling of the MTM disturbance run against the damping ratio, at two
# stiffness levels: the second-order picture (overshoot falls to zero at zeta = 1, settling is
# fastest near it) measured on the simulated arm.
name: damping_stiffness_mtm
title: MTM pushed 2 N along y - overshoot and settling against damping ratio and stiffness
scenario: disturbance_mtm
grid:
  controller.stiffness:
    - [200.0, 200.0, 200.0, 0.2, 0.2, 0.2]
    - [400.0, 400.0, 400.0, 0.2, 0.2, 0.2]
  controller.damping_ratio: [0.5, 0.7, 1.0, 1.4]
x: controller.damping_ratio
series: controller.stiffness
metrics: [overshoot_ratio, settling_time_s, peak_deviation_m]
