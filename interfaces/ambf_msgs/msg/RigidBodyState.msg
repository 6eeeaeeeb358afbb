# AMBF: a body's state (topic <namespace><name>/State). A multibody's joint data is carried on
# its root body's State.
std_msgs/Header header
uint32 sim_step
std_msgs/String identifier
std_msgs/String name
float32 wall_time
float32 sim_time
float32 mass
# Principal inertia (ix, iy, iz). AMBF's ROS 1 name is pInertia; ROS 2 field names are
# lower snake case (rosidl refuses capitals), the CDR layout is the same.
geometry_msgs/Point p_inertia
geometry_msgs/Pose pose
geometry_msgs/Twist twist
geometry_msgs/Wrench wrench
string[] children_names
string[] joint_names
float32[] joint_positions
float32[] joint_velocities
float32[] joint_efforts
