"""A robot with its calibration: what `dvrk-controller` and `dvrk-sim` load for their
`overlay` parameter."""

from __future__ import annotations

from pathlib import Path

from dvrk_impedance.calibration import dvrk_gc
from dvrk_impedance.model import robot as model


def load(robot: str, overlay: str = "") -> model.Robot:
    """The robot (a shipped name or an ADF path) with `overlay`: an inertial overlay YAML
    (model.overlay: its masses and centres of mass replace the file's, in both engines) or a
    dVRK gc-MTMx.json (its lumped model becomes the robot's gravity; Pinocchio only: the
    simulated physics keeps the description's masses). Empty: the description as it is."""
    if overlay and Path(overlay).suffix.lower() == ".json":
        return dvrk_gc.with_gc_gravity(model.load(robot), dvrk_gc.read(overlay), overlay)
    return model.load(robot, overlay=overlay or None)
