# Impedance control follows straight lines: KUKA 0.4 m along x at 0.1 m/s, MTM 0.1 m at 0.05 m/s.
# The KUKA starts beside itself (tool down at x -0.2, y 0.5, z 0.3 m): a 0.4 m stroke along x in
# front of it would leave the workspace of an arm with 0.8 m of reach.
name: line_following
title: Impedance control tracks a line (KUKA 0.4 m at 0.1 m/s, MTM 0.1 m at 0.05 m/s)
robot: mtm
duration: 4.5
controller:
  mode: impedance
  trajectory: line
  trajectory_direction: [1.0, 0.0, 0.0]
  trajectory_loops: 1
runs:
  - label: mtm
    robot: mtm
    duration: 4.6
    controller:
      stiffness: [400.0, 400.0, 400.0, 0.2, 0.2, 0.2]
      trajectory_extent: 0.1
      trajectory_speed: 0.05
  - label: kuka
    robot: kuka
    duration: 8.7
    initial_joint_positions: [1.7422, 0.6086, 0.2839, -1.6415, -0.2026, 0.9205, -1.0406]
    controller:
      stiffness: [1500.0, 1500.0, 1500.0, 100.0, 100.0, 100.0]
      nullspace_stiffness: 20.0
      nullspace_damping: 2.0
      trajectory_extent: 0.4
      trajectory_speed: 0.1
check:
  kind: tracking
  rms_max: 0.002  # [m]
  max_max: 0.005  # [m]
quick:
  runs:
    - label: mtm
      robot: mtm
      duration: 4.6
      controller: {stiffness: [400.0, 400.0, 400.0, 0.2, 0.2, 0.2], trajectory_extent: 0.1, trajectory_speed: 0.05}
    - label: kuka
      robot: kuka
      duration: 2.5
      initial_joint_positions: [1.7422, 0.6086, 0.2839, -1.6415, -0.2026, 0.9205, -1.0406]
      controller:
        stiffness: [1500.0, 1500.0, 1500.0, 100.0, 100.0, 100.0]
        nullspace_stiffness: 20.0
        nullspace_damping: 2.0
        trajectory_extent: 0.1
        trajectory_speed: 0.1
