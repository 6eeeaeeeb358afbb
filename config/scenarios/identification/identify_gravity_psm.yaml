# Gravity identification (issue 22): the simulated PSM is a "true" arm whose masses and
# centres of mass differ from the ADF file's (the overlay below: masses +-30 %, centres of
# mass +-2 cm); the controller's model is the file's. Gravity hold drifts; the arm is moved
# with move_jp through `excitation.count` configurations picked for the regressor's
# condition number, each held until settled, and recorded; dvrk-identify's fit of that bag
# is written as an overlay; g(q) is compared on held-out configurations and the hold rerun.
# Run: dvrk-identify --scenario identify_gravity_psm [--quick] [--out out/]
name: identify_gravity_psm
title: Gravity parameters of a PSM identified from a recorded bag - g within 1 % and the hold drift down 100x
robot: psm
true_arm:  # mass [kg], com [m] in the body's frame (the overlay format)
  pitch_link: {mass: 2.1, com: [-0.1, 0.02, -0.02]}
  insertion_link: {mass: 1.3, com: [-0.02, 0.0, 0.03]}
  tool_roll_link: {mass: 0.21, com: [0.0, -0.02, -0.18]}
  wrist_pitch_link: {mass: 0.026, com: [-0.015, 0.02, -0.02]}
  wrist_yaw_link: {mass: 0.007, com: [0.025, -0.02, -0.02]}
excitation: {count: 40, hold: 2.5, seed: 1, rate: 100}  # configurations, hold [s], Halton seed, bag rate [Hz]
identify: {velocity_threshold: 0.01, settle: 1.8, com_box: 0.05}  # [rad/s], [s], [m]
held_out: {count: 20, seed: 7}
hold: {count: 10, seed: 6, duration: 5.0}  # gravity hold before and after: configurations, [s]
check:
  g_rms_max: 0.01  # identified g(q) vs the true arm's on the held-out configurations, RMS / RMS
  drift_max: 1.0e-4  # [rad] identified model's hold drift over the hold, worst configuration
  drift_ratio_min: 100  # nominal drift over identified drift, at every configuration
quick:
  excitation: {count: 6}
  held_out: {count: 5}
  hold: {count: 2, duration: 1.0}
