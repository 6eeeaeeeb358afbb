# The contact scenario of teleop_contact.yaml (the same hand, PSM, block and feedback) with a
# one-way delay on both directions of the channel (PSM commands, MTM feedback): 0, 50, 150
# and 300 ms, the passivity layer (time-domain passivity observer and controller,
# dvrk_impedance/teleop/passivity.py) on and off. With it on, every delay passes: the contact
# peak within 1.5x the undelayed peak, the MTM never faster than 1.5x its commanded speed, the
# channel's energy (measured at its two ports) never under -1 mJ, and the kinetic energy
# decaying. With it off, 150 ms goes unstable: the layer is what makes the difference.
name: teleop_delay
title: >-
  Teleoperation into a block with 0, 50, 150, 300 ms one-way delay - with the passivity layer
  every delay settles (contact peak, MTM speed, channel energy bounded); without it 150 ms
  goes unstable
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
runs:
  - {label: delay0_on, teleop: {delay: 0.0}}
  - {label: delay50ms_on, teleop: {delay: 0.05}}
  - {label: delay150ms_on, teleop: {delay: 0.15}}
  - {label: delay300ms_on, teleop: {delay: 0.3}}
  - {label: delay0_off, teleop: {delay: 0.0, passivity: false}}
  - {label: delay50ms_off, teleop: {delay: 0.05, passivity: false}}
  - {label: delay150ms_off, teleop: {delay: 0.15, passivity: false}}
  - {label: delay300ms_off, teleop: {delay: 0.3, passivity: false}}
check:
  kind: teleop_delay
  peak_ratio_max: 1.5         # contact peak over the undelayed one's without the layer
  speed_ratio_max: 1.5        # the MTM's top speed over its commanded (the hand's) speed
  energy_min: -0.001          # [J] the channel's energy, measured at its ports
  energy_decay_max: 0.01      # the tips' kinetic energy at the end under 1 % of its peak after contact
  unstable_without_layer: [0.15]
  contact_min: 0.5            # [N] touching
  settle: 0.5                 # [s]
quick:  # the test suite's: the reference, and 150 ms with the layer on and off
  duration: 3.5
  runs:
    - {label: delay0_off, teleop: {delay: 0.0, passivity: false}}
    - {label: delay150ms_on, teleop: {delay: 0.15}}
    - {label: delay150ms_off, teleop: {delay: 0.15, passivity: false}}
