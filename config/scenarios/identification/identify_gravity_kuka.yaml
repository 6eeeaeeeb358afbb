# Gravity identification (issue 22): the simulated KUKA LBR is a "true" arm whose masses and
# centres of mass differ from the ADF file's (the overlay below: masses +-30 %, centres of
# mass +-2 cm); the controller's model is the file's. Gravity hold drifts; the arm is moved
# with move_jp through `excitation.count` configurations picked for the regressor's
# condition number, each held until settled, and recorded; dvrk-identify's fit of that bag
# is written as an overlay; g(q) is compared on held-out configurations and the hold rerun.
# Run: dvrk-identify --scenario identify_gravity_kuka [--quick] [--out out/]
name: identify_gravity_kuka
title: Gravity parameters of a KUKA LBR identified from a recorded bag - g within 1 % and the hold drift down 100x
robot: kuka
true_arm:  # mass [kg], com [m] in the body's frame (the overlay format)
  link2: {mass: 2.436, com: [-0.02, 0.06, 0.07]}
  link3: {mass: 5.278, com: [-0.02, 0.03, 0.11]}
  link4: {mass: 2.436, com: [0.0, -0.06, 0.1]}
  link5: {mass: 2.808, com: [-0.02, 0.04, 0.09]}
  link6: {mass: 1.645, com: [0.02, -0.02, 0.04]}
  link7: {mass: 0.78, com: [-0.02, 0.0, 0.0]}
excitation: {count: 40, hold: 2.5, seed: 1, rate: 100}  # configurations, hold [s], Halton seed, bag rate [Hz]
identify: {velocity_threshold: 0.01, settle: 1.8, com_box: 0.05}  # [rad/s], [s], [m]
held_out: {count: 20, seed: 7}
hold: {count: 10, seed: 6, duration: 5.0}  # gravity hold before and after: configurations, [s]
check:
  g_rms_max: 0.01  # identified g(q) vs the true arm's on the held-out configurations, RMS / RMS
  drift_max: 1.0e-4  # [rad] identified model's hold drift over the hold, worst configuration
  drift_ratio_min: 100  # nominal drift over identified drift, at every configuration
quick:  # the test suite's: the KUKA's joints settle in a tenth of the MTM wrist's time
  excitation: {count: 5, hold: 0.8, move_velocity: 3.0, move_acceleration: 10.0}
  identify: {settle: 0.3, velocity_threshold: 0.01}
  held_out: {count: 5}
  hold: {count: 2, duration: 1.0}
