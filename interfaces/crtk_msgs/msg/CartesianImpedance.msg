# Cartesian impedance set-point (topic servo_ci): the frame the gains act in (force
# orientation and position, torque orientation) and per-axis gains for each sign of the error.
std_msgs/Header header
geometry_msgs/Quaternion force_orientation
geometry_msgs/Vector3 force_position
geometry_msgs/Quaternion torque_orientation
CartesianImpedanceHalfPlaneGains position_positive
CartesianImpedanceHalfPlaneGains position_negative
CartesianImpedanceHalfPlaneGains orientation_positive
CartesianImpedanceHalfPlaneGains orientation_negative
