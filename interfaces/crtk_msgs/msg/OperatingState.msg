# A CRTK arm's state machine, published on every change (topic operating_state).
# Standard states: DISABLED, ENABLED, PAUSED, FAULT.
std_msgs/Header header
string state
bool is_homed
bool is_busy
