# A box on a table in the tip's path. Soft along the path, the impedance controller stops at
# the box and presses no harder than K times its tracking error; the stiff PD baseline on the
# same path shoves the box along the table.
name: obstacle
title: A box in the path - impedance (K 20 N/m along the path) stops at it, the PD baseline pushes it away
robot: mtm
duration: 6.0
scene: table_box.yaml
controller:
  trajectory: line
  trajectory_direction: [-1.0, 0.0, 0.0]
  trajectory_extent: 0.1
  trajectory_speed: 0.02
  trajectory_loops: 1
runs:
  - label: impedance
    controller: {mode: impedance, stiffness: [20.0, 300.0, 300.0, 0.2, 0.2, 0.2]}
  - label: pd_baseline
    controller: {mode: pd_baseline}
check:
  kind: obstacle
  object: box
  impedance_moved_max: 0.01  # [m]
  baseline_moved_min: 0.05  # [m]
  contact_min: 0.1  # [N]: in contact above this
  target_speed_max: 0.002  # [m/s]: the bound K e is checked where the target is at rest
