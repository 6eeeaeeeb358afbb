"""Inertial overlays: a robot's identified masses and centres of mass laid over its ADF file.

No CAD or ADF file gets a real arm's masses right; `dvrk-identify` fits them to a bag and writes
them as an overlay, which `load(robot, overlay=path)` applies on top of the description (both
engines then use it: Pinocchio through `Robot`, MuJoCo through `mujoco_model.build`).

The file (YAML):

    overlay: 1                       # format version
    robot: mtm                       # what it was identified for (informative)
    bodies:
      upper_arm:                     # a body name of the ADF file
        mass: 11.2                   # [kg], > 0
        com: [-0.31, 0.002, 0.0]     # [m] centre of mass in the body's frame (ADF frame)
        inertia: [ixx, iyy, izz, ixy, ixz, iyz]   # [kg m^2] about the com, body axes; optional

A body the overlay leaves out keeps its file values; a key a body leaves out keeps its file
value. Without `inertia`, the inertia about the centre of mass scales with the mass (the
radii of gyration are kept). Errors name the overlay file, the block and the key.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import yaml

from dvrk_impedance.model.blocks import UniqueKeyLoader
from dvrk_impedance.model.mechanism import Description, DescriptionError

FORMAT = 1
TOP_KEYS = ("overlay", "robot", "source", "bodies")
BODY_KEYS = ("mass", "com", "inertia")


def _finite(values, n) -> np.ndarray | None:
    """(n,) floats from a list of n finite numbers, else None."""
    ok = isinstance(values, list) and len(values) == n
    ok = ok and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    if not ok or not all(math.isfinite(v) for v in values):
        return None
    return np.array(values, dtype=float)


def read(path) -> dict[str, dict]:
    """{body name: {"mass": kg, "com": (3,) m, "inertia": (3,3) kg m^2}} (keys as given) of
    an overlay file, checked for form; `apply` checks the names against a description."""
    path = Path(path)
    try:
        with open(path) as f:
            doc = yaml.load(f, Loader=UniqueKeyLoader)
    except OSError as exc:
        raise DescriptionError(path, "overlay", None, exc.strerror or str(exc)) from None
    except yaml.YAMLError as exc:
        raise DescriptionError(path, "overlay", None, f"not YAML: {exc}") from None
    if not isinstance(doc, dict):
        raise DescriptionError(path, "overlay", None, "expected a mapping with 'bodies'")
    unknown = sorted(set(doc) - set(TOP_KEYS), key=str)
    if unknown:
        raise DescriptionError(path, "top level", unknown[0], f"unknown key (known: {TOP_KEYS})")
    if doc.get("overlay", FORMAT) != FORMAT:
        raise DescriptionError(
            path, "top level", "overlay", f"format {doc['overlay']!r} unknown (this is {FORMAT})"
        )
    bodies = doc.get("bodies")
    if not isinstance(bodies, dict) or not bodies:
        raise DescriptionError(path, "top level", "bodies", "expected a mapping of body names")
    out = {}
    for name, node in bodies.items():
        block = f"bodies: {name}"
        if not isinstance(node, dict) or not node:
            raise DescriptionError(path, block, None, f"expected a mapping of {BODY_KEYS}")
        unknown = sorted(set(node) - set(BODY_KEYS), key=str)
        if unknown:
            raise DescriptionError(path, block, unknown[0], f"unknown key (known: {BODY_KEYS})")
        entry = {}
        if "mass" in node:
            m = node["mass"]
            if isinstance(m, bool) or not isinstance(m, (int, float)) or not math.isfinite(m):
                raise DescriptionError(path, block, "mass", f"expected a number [kg], got {m!r}")
            if m <= 0:
                raise DescriptionError(path, block, "mass", f"must be > 0 [kg], got {m}")
            entry["mass"] = float(m)
        if "com" in node:
            com = _finite(node["com"], 3)
            if com is None:
                raise DescriptionError(
                    path, block, "com", f"expected 3 finite numbers [m], got {node['com']!r}"
                )
            entry["com"] = com
        if "inertia" in node:
            entry["inertia"] = _inertia(path, block, node["inertia"])
        out[str(name)] = entry
    return out


def _inertia(path, block, value) -> np.ndarray:
    v = _finite(value, 6)
    if v is None:
        raise DescriptionError(
            path,
            block,
            "inertia",
            f"expected [ixx, iyy, izz, ixy, ixz, iyz] [kg m^2], got {value!r}",
        )
    ixx, iyy, izz, ixy, ixz, iyz = v
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    principal = np.linalg.eigvalsh(inertia)
    a, b, c = principal
    if a <= 0 or c > a + b + 1e-12:
        raise DescriptionError(
            path, block, "inertia",
            f"not a rigid body's inertia (principal moments {principal.tolist()}: must be > 0 "
            "and meet the triangle inequality)",
        )  # fmt: skip
    return inertia


def apply(description: Description, path) -> Description:
    """A new description with the overlay file's bodies replaced (the original unchanged)."""
    path = Path(path)
    entries = read(path)
    bodies = dict(description.bodies)
    moving = [n for n in bodies if n != description.root]
    for name, entry in entries.items():
        if name not in bodies:
            raise DescriptionError(
                path, f"bodies: {name}", None,
                f"unknown link: {description.path.name} has no body {name!r} "
                f"(bodies: {', '.join(moving)})",
            )  # fmt: skip
        if name == description.root:
            raise DescriptionError(
                path, f"bodies: {name}", None, "is the fixed base: its inertia does nothing"
            )
        body = bodies[name]
        mass = entry.get("mass", body.mass)
        if mass <= 0:
            raise DescriptionError(
                path, f"bodies: {name}", "mass", f"missing: the file's body has mass {body.mass}"
            )
        inertia = entry.get("inertia")
        if inertia is None:
            inertia = body.inertia * (mass / body.mass if body.mass > 0 else 1.0)
        bodies[name] = dataclasses.replace(
            body,
            mass=mass,
            com=entry.get("com", body.com).copy(),
            inertia=inertia,
            inertia_source=f"overlay {path.name}",
        )
    return dataclasses.replace(description, bodies=bodies)


def write(path, bodies: dict[str, dict], *, robot: str = "", source: str = "") -> Path:
    """Write an overlay file: bodies as in `read` (mass [kg], com (3,) [m], inertia optional)."""
    path = Path(path)
    doc = {"overlay": FORMAT, "robot": robot, "source": source, "bodies": {}}
    for name, entry in bodies.items():
        node = {}
        if "mass" in entry:
            node["mass"] = float(entry["mass"])
        if "com" in entry:
            node["com"] = [float(x) for x in entry["com"]]
        if entry.get("inertia") is not None:
            i = np.asarray(entry["inertia"], dtype=float)
            six = (i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2])
            node["inertia"] = [float(x) for x in six]
        doc["bodies"][name] = node
    header = "# Inertial overlay (dvrk_impedance.model.overlay): mass [kg], com [m], body frame\n"
    path.write_text(header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
    return path
