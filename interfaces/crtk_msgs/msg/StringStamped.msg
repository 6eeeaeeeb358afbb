# A stamped string, e.g. a state_command: enable, disable, home, unhome, pause, resume.
std_msgs/Header header
string string
