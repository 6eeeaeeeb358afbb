"""Control: laws, limits and filters, task-space terms, trajectories, the controller core."""
