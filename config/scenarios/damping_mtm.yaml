# Damping against theory: the MTM holds its pose under impedance control with three damping
# ratios and takes the disturbance scenario's push (2 N along y for 0.2 s). How far it swings
# through its pose on the way back must be what the second-order model predicts:
# Lambda e'' + D e' + K e = F, Lambda the Pinocchio task inertia at the pose,
# D = 2 zeta sqrt(Lambda_ii K_ii) (the controller's diagonal design).
name: damping_mtm
title: Damping ratio 0.5, 0.7, 1.0 on the MTM under the same push - the return overshoots as the second-order model with the arm's task inertia predicts
robot: mtm
duration: 2.0  # [s] simulated
controller:
  mode: impedance
  stiffness: [400.0, 400.0, 400.0, 0.2, 0.2, 0.2]  # [N/m] x3, [N m/rad] x3
  damping_design: diagonal
events:
  - {at: 0.5, push: [0.0, 2.0, 0.0]}  # [N] at the tip, base frame
  - {at: 0.7, push: [0.0, 0.0, 0.0]}
runs:
  - {label: zeta0.5, controller: {damping_ratio: 0.5}}
  - {label: zeta0.7, controller: {damping_ratio: 0.7}}
  - {label: zeta1.0, controller: {damping_ratio: 1.0}}
check:
  kind: damping
  axis: y
  tolerance: 0.005  # |measured - predicted| overshoot ratio
  band: 0.0005  # [m]
