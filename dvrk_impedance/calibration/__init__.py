"""Identification of an arm's gravity parameters from a bag (`dvrk-identify`).

regressor (the gravity regressor per body, base parameters) <- samples (a bag's quasi-static
samples) <- fit (bounded least squares, the report) <- dvrk_gc (the dVRK's gc-MTMx.json
model, both ways) <- excitation (configurations, a recorded move_jp excitation) <- proof (the
identify_gravity_* scenarios) <- cli (`dvrk-identify`). Pure: no rclpy.
"""
