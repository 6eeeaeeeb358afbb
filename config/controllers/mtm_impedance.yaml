# Cartesian impedance of the MTM: compliant in translation, critically damped (D from Lambda).
# dvrk-controller --ros-args --params-file config/controllers/mtm_impedance.yaml
/**:
  ros__parameters:
    robot: mtm
    mode: impedance
    stiffness: [200.0, 200.0, 200.0, 0.2, 0.2, 0.2]  # [N/m] x3, [N m/rad] x3
    damping_ratio: 1.0
    # inertia left empty: M_d = Lambda, no force sensor needed
    max_torque_rate: 1000.0  # [N m/s]
    gain_time_constant: 0.05  # [s]
