# Paper Fig. 6: under gravity compensation alone, each arm stays where it is put.
name: gravity_hold
title: Gravity compensation holds KUKA and MTM in 10 random configurations each
robot: mtm
duration: 5.0
controller:
  mode: gravity
random_configurations: {count: 10, seed: 6}
runs:
  - {label: mtm, robot: mtm}
  - {label: kuka, robot: kuka}
check:
  kind: hold
  max_drift: 0.001  # [rad] over the run
quick:
  duration: 2.0
  random_configurations: {count: 2, seed: 6}
