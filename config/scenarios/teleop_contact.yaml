# Teleoperation with force feedback, two arms on one clock (in-process lockstep). The operator's
# hand is the MTM's impedance controller: its target goes 8 cm down a line (MTM -z) at 4 cm/s,
# the handle follows through the spring-damper K, D, and the hand stops there (the target holds
# from 2.38 s, the end of the line's way out). The PSM follows at scale 0.2 (1.6 cm) and
# meets the block of psm_box.yaml 1 cm down; the block's contact force, rotated into the MTM
# base and scaled, pushes the MTM back through its controller (servo_cf: tau += J^T w).
name: teleop_contact
title: >-
  MTM drives PSM1 (scale 0.2) into a block - the MTM feels force_scale x the contact force,
  slows at the contact, and the coupled loop settles (kinetic energy decays)
robot: mtm
duration: 4.0
controller:
  mode: impedance
  stiffness: [200.0, 200.0, 200.0, 0.2, 0.2, 0.2]
  damping_ratio: 1.0
  trajectory: line
  trajectory_direction: [0.0, 0.0, -1.0]
  trajectory_extent: 0.08
  trajectory_speed: 0.04
  trajectory_delay: 0.3
events:
  - {at: 2.38, set: {trajectory: hold}}
teleop:
  psm: psm
  scene: psm_box.yaml
  scale: 0.2
  force_scale: 0.2
  max_force: 5.0
check:
  kind: teleop
  ratio_tolerance: 0.05       # feedback / contact within 5 % of force_scale (below max_force)
  correlation_min: 0.9
  slowdown_max: 0.8           # the MTM's speed in contact under 80 % of its speed before
  energy_decay_max: 0.01      # the tips' kinetic energy at the end under 1 % of its peak after contact
  contact_min: 0.5            # [N] touching
  settle: 0.5                 # [s]
quick:
  duration: 3.5
