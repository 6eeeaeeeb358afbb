# The original work's gain sweep: the paper's plain impedance law (no feed-forward) drives the
# MTM's tip three times back and forth along a 5 cm stroke; the target jumps to the other end
# each time the tip gets within 2 mm of it (the turn-around the paper implies; the waypoints
# are the controller's parameters), so a soft arm, lagging its target by a whole stroke, takes
# longer. The paper: about 5 s falling to 2.5 s
# as the stiffness rises.
name: gain_sweep
title: Three loops of a 5 cm stroke, the target turning when the tip reaches each end - completion time falls as stiffness grows (paper - about 5 s to 2.5 s)
paper: >-
  The paper reports about 5 s for the three loops at low stiffness, falling to about 2.5 s as
  the stiffness rises. Here about 5.6 s at K = 35 N/m, 3.9 s at 70 and 2.8 s at 140: the same
  halving over a fourfold stiffness, as a critically damped arm gives, whose stroke time goes
  as 1 / omega_n = sqrt(Lambda_xx / K) (Lambda_xx about 1.1 kg at this pose). Where they
  differ: the paper gives neither its stiffness values nor how close to an end counts as
  reached, so K and the 2 mm band are ours, chosen to land in the paper's range; the
  controller turns the target in its own period, one period after the tip of the state it
  answered is within the band, so reruns are identical over DDS and in-process. On a
  clock-driven line (gain_sweep_timed, K = 100, 300, 900 N/m) completion only moves by the
  tip's lag, 7.20 to 6.82 s: the target's timetable dominates, and the paper's effect cannot
  show.
robot: mtm
duration: 7.0
controller:
  mode: impedance
  use_feedforward: false
  damping_ratio: 1.0
waypoints:
  offsets: [[0.05, 0.0, 0.0], [0.0, 0.0, 0.0]]  # [m] from the tip's first position, in turn
  band: 0.002  # [m]: an end is reached within this
  loops: 3
runs:
  - {label: K35, controller: {stiffness: [35.0, 35.0, 35.0, 0.2, 0.2, 0.2]}}
  - {label: K70, controller: {stiffness: [70.0, 70.0, 70.0, 0.2, 0.2, 0.2]}}
  - {label: K140, controller: {stiffness: [140.0, 140.0, 140.0, 0.2, 0.2, 0.2]}}
check:
  kind: gain_sweep
  band: 0.002  # [m]
  speedup_min: 1.5  # softest completion time over the stiffest
  smoothing: 50  # samples of the moving average the velocity noise is measured against
quick:
  duration: 3.0
  waypoints: {loops: 1}
