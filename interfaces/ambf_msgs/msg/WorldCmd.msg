# AMBF: lockstep ("step throttling"). With throttling enabled the physics advances by
# n_skip_steps steps each time step_clock differs from the previous command's.
bool enable_step_throttling
bool step_clock
uint8 n_skip_steps
