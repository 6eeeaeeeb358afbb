"""Interface adapters of the simulator: thin translations between messages and the world core."""
