# Cartesian impedance of the KUKA LBR, with a nullspace posture spring for its redundancy.
/**:
  ros__parameters:
    robot: kuka
    mode: impedance
    stiffness: [1500.0, 1500.0, 1500.0, 100.0, 100.0, 100.0]
    damping_ratio: 1.0
    nullspace_stiffness: 20.0
    nullspace_damping: 2.0
