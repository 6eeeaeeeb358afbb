# The stiff PD position controller the impedance controller is compared with.
/**:
  ros__parameters:
    robot: mtm
    mode: pd_baseline
    baseline_stiffness: [3000.0, 3000.0, 3000.0, 1.0, 1.0, 1.0]
    baseline_damping: [60.0, 60.0, 60.0, 0.02, 0.02, 0.02]
