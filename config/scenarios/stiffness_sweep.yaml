# Hooke's law, judged on the simulator's side: K = 100, 200, 400 N/m along y, the same push;
# the push it applied over K times the deflection of its measured tip must be 1 within 5 %.
name: stiffness_sweep
title: Under the same 1 N push along y, the push the simulator applied is K times the deflection of its measured tip (K = 100, 200, 400 N/m)
robot: mtm
duration: 4.0
controller:
  mode: impedance
  damping_ratio: 1.0
events:
  - {at: 0.5, push: [0.0, 1.0, 0.0]}
runs:
  - {label: K100, controller: {stiffness: [400.0, 100.0, 400.0, 0.2, 0.2, 0.2]}}
  - {label: K200, controller: {stiffness: [400.0, 200.0, 400.0, 0.2, 0.2, 0.2]}}
  - {label: K400, controller: {stiffness: [400.0, 400.0, 400.0, 0.2, 0.2, 0.2]}}
check:
  kind: stiffness
  axis: y
  steady: 0.5  # [s] averaged at the end
  tolerance: 0.05
quick:
  duration: 3.0
