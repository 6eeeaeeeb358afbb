# gain_sweep on a clock-driven target: the line's turn-arounds come on time whatever the tip
# does. The paper's plain law lags the moving target; the stiffer, the sooner the tip completes
# three back-and-forth loops (and the noisier its velocity may get), but only by the lag, a
# fraction of a second (compare gain_sweep, where the target waits for the tip).
name: gain_sweep_timed
title: Three loops of a timed line (the target turns on the clock) at three stiffness levels - completion time falls as stiffness grows
robot: mtm
duration: 8.5
controller:
  mode: impedance
  use_feedforward: false
  damping_ratio: 1.0
  trajectory: line
  trajectory_direction: [1.0, 0.0, 0.0]
  trajectory_extent: 0.05
  trajectory_speed: 0.05
  trajectory_loops: 3
runs:
  - {label: K100, controller: {stiffness: [100.0, 100.0, 100.0, 0.2, 0.2, 0.2]}}
  - {label: K300, controller: {stiffness: [300.0, 300.0, 300.0, 0.2, 0.2, 0.2]}}
  - {label: K900, controller: {stiffness: [900.0, 900.0, 900.0, 0.2, 0.2, 0.2]}}
check:
  kind: gain_sweep
  band: 0.0005  # [m]: done once the tip stays this close to the end of the line
  smoothing: 50  # samples of the moving average the velocity noise is measured against
quick:
  duration: 5.5
  controller: {trajectory_extent: 0.03}
