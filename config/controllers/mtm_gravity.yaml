# Gravity compensation of the MTM: the arm floats wherever it is put.
# dvrk-controller --ros-args --params-file config/controllers/mtm_gravity.yaml
/**:
  ros__parameters:
    robot: mtm
    mode: gravity
