"""MuJoCo world and the simulator node speaking the dVRK CRTK topics."""
