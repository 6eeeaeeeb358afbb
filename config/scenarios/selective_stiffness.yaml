# Stiff in x and y, soft in z: a push along all three axes moves the tip mostly along z, and
# once released x and y are back on the path while z is still off it.
name: selective_stiffness
title: x/y stiff (500 N/m), z soft (20 N/m) - a 1 N push on every axis deflects z far more
robot: mtm
duration: 3.0
controller:
  mode: impedance
  stiffness: [500.0, 500.0, 20.0, 0.2, 0.2, 0.2]
  damping_ratio: 1.0
events:
  - {at: 0.5, push: [1.0, 1.0, 1.0]}
  - {at: 1.5, push: [0.0, 0.0, 0.0]}
check:
  kind: selective
  ratio_min: 10.0  # peak z deflection over the larger of x and y
  band: 0.0005  # [m]: x and y back within it, z still beyond it
  return_time: 0.3  # [s] after the release
