# The main job: the MTM follows a line along x under impedance control and is pushed off it
# halfway; the claim is that it returns critically damped (no overshoot) and settles fast.
name: disturbance_mtm
title: MTM on a line along x, pushed 2 N along y for 0.2 s, returns critically damped
robot: mtm
duration: 4.5  # [s] simulated
controller:
  mode: impedance
  stiffness: [400.0, 400.0, 400.0, 0.2, 0.2, 0.2]  # [N/m] x3, [N m/rad] x3
  damping_ratio: 1.0
  trajectory: line
  trajectory_direction: [1.0, 0.0, 0.0]
  trajectory_extent: 0.1  # [m]
  trajectory_speed: 0.05  # [m/s]
  trajectory_loops: 1
events:
  - {at: 1.0, push: [0.0, 2.0, 0.0]}  # [N] at the tip, base frame
  - {at: 1.2, push: [0.0, 0.0, 0.0]}
check:
  kind: disturbance
  axis: y
  overshoot_max: 0.012  # of the peak deviation: zeta 1.0 gives 0.0071, zeta 0.8 0.0172
  settling_max: 1.0  # [s] after the push, to within the band
  band: 0.0005  # [m]
