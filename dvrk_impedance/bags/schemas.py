"""Message definitions and QoS profiles as rosbag2 stores them in MCAP, and the bag error type.

- schema text (encoding ``ros2msg``): the ``.msg`` definition followed by every dependency,
  each once, separated the rosbag2 way (a line of 80 ``=`` then ``MSG: pkg/msg/Type``); the
  ``.msg`` files are found under ``share/<pkg>/msg`` of this interpreter or the ament index;
- channel metadata ``offered_qos_profiles``: the rosbag2 QoS YAML.
"""

from __future__ import annotations

import copy
import functools
import os
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

SEPARATOR = "=" * 80
# rmw's "infinite" duration (RMW_DURATION_INFINITE), as rosbag2 writes it.
DURATION_INFINITE = {"sec": 9223372036, "nsec": 854775807}
DEFAULT_QOS: dict[str, Any] = {
    "history": "keep_last",
    "depth": 1000,
    "reliability": "reliable",
    "durability": "volatile",
    "deadline": dict(DURATION_INFINITE),
    "lifespan": dict(DURATION_INFINITE),
    "liveliness": "automatic",
    "liveliness_lease_duration": dict(DURATION_INFINITE),
    "avoid_ros_namespace_conventions": False,
}
_QOS_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")


class BagError(Exception):
    """A bag cannot be written or read; the message names the file (or topic) and the problem."""


# --------------------------------------------------------------------------------------------
# Message definitions (schemas)
# --------------------------------------------------------------------------------------------

_PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 "
    "string wstring".split()
)
_TYPE_RE = re.compile(r"^([A-Za-z0-9_]+)/(?:msg/)?([A-Za-z0-9_]+)$")


def split_type(msg_type: str) -> tuple[str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> ('pkg', 'Type'); BagError otherwise."""
    match = _TYPE_RE.match(msg_type)
    if not match:
        raise BagError(f"message type {msg_type!r}: expected 'pkg/msg/Type'")
    return match.group(1), match.group(2)


def _share_dirs(package: str) -> list[Path]:
    """Candidate share/<package> directories: this interpreter's prefix, then the ament index."""
    dirs = [Path(sys.prefix) / "share" / package]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share" / package)
    try:  # optional: resolves packages installed in other overlays
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory(package)))
    except Exception:  # not installed, or the package is unknown to the index
        pass
    return dirs


def _msg_text(package: str, name: str) -> str:
    for share in _share_dirs(package):
        path = share / "msg" / f"{name}.msg"
        if path.is_file():
            return path.read_text(encoding="utf-8")
    raise BagError(
        f"message type {package}/msg/{name}: no {name}.msg under share/{package}/msg "
        f"(looked in {sys.prefix} and the ament index)"
    )


def _msg_dependencies(package: str, text: str) -> list[str]:
    """Complex field types of a .msg text, in order of first use, as 'pkg/msg/Type'."""
    deps: list[str] = []
    for raw_line in text.splitlines():
        line = raw_line.split("#", 1)[0].strip()
        if not line:
            continue
        tokens = line.split()
        type_token = tokens[0]
        if len(tokens) > 1 and ("=" in tokens[1] or tokens[2:3] and tokens[2].startswith("=")):
            continue  # constant (NAME=value): always a primitive type
        base = re.sub(r"\[.*\]$", "", type_token)  # strip array suffix: [], [N], [<=N]
        base = base.split("<=", 1)[0]  # strip string bound: string<=N
        if base in _PRIMITIVES:
            continue
        if "/" in base:
            dep_pkg, dep_name = split_type(base)
        else:
            dep_pkg, dep_name = package, base
        full = f"{dep_pkg}/msg/{dep_name}"
        if full not in deps:
            deps.append(full)
    return deps


@functools.lru_cache(maxsize=256)  # every bag writes the schemas of its topics' types
def message_definition(msg_type: str) -> str:
    """Full ``ros2msg`` schema text for ``msg_type`` ('pkg/msg/Type'), as rosbag2 writes it.

    The type's own .msg text, then for each dependency not yet written (depth first, in order of
    first use): a newline, 80 ``=``, ``MSG: pkg/msg/Type`` and that type's text.
    """
    package, name = split_type(msg_type)
    seen = {f"{package}/msg/{name}"}

    def expand(pkg: str, type_name: str) -> str:
        text = _msg_text(pkg, type_name)
        out = text
        for dep in _msg_dependencies(pkg, text):
            if dep in seen:
                continue
            seen.add(dep)
            dep_pkg, dep_name = split_type(dep)
            body = expand(dep_pkg, dep_name)
            out += f"\n{SEPARATOR}\nMSG: {dep}\n{body}"
        return out

    return expand(package, name)


# --------------------------------------------------------------------------------------------
# QoS YAML
# --------------------------------------------------------------------------------------------


def normalise_qos(profile: Mapping[str, Any] | None) -> dict[str, Any]:
    qos = {**DEFAULT_QOS, **(dict(profile) if profile else {})}
    for key in _QOS_DURATIONS:
        value = qos[key]
        if isinstance(value, int):  # nanoseconds
            value = {"sec": value // 1_000_000_000, "nsec": value % 1_000_000_000}
        qos[key] = {"sec": int(value["sec"]), "nsec": int(value["nsec"])}
    for key in ("history", "reliability", "durability", "liveliness"):
        qos[key] = str(qos[key]).lower()
    qos["depth"] = int(qos["depth"])
    qos["avoid_ros_namespace_conventions"] = bool(qos["avoid_ros_namespace_conventions"])
    unknown = set(qos) - set(DEFAULT_QOS)
    if unknown:
        raise BagError(f"QoS profile: unknown keys {sorted(unknown)}")
    return qos


def qos_profiles_yaml(profiles: Sequence[Mapping[str, Any]] | Mapping[str, Any] | None) -> str:
    """rosbag2's ``offered_qos_profiles`` YAML string for one profile or a list of them.

    Missing keys take :data:`DEFAULT_QOS`; durations are ``{sec, nsec}`` dicts or int ns.
    """
    if profiles is None or isinstance(profiles, Mapping):
        profiles = [profiles]
    lines: list[str] = []
    for profile in profiles:
        qos = normalise_qos(profile)
        lines.append(f"- history: {qos['history']}")
        lines.append(f"  depth: {qos['depth']}")
        lines.append(f"  reliability: {qos['reliability']}")
        lines.append(f"  durability: {qos['durability']}")
        for key in ("deadline", "lifespan"):
            lines += [f"  {key}:", f"    sec: {qos[key]['sec']}", f"    nsec: {qos[key]['nsec']}"]
        lines.append(f"  liveliness: {qos['liveliness']}")
        lease = qos["liveliness_lease_duration"]
        lines += ["  liveliness_lease_duration:", f"    sec: {lease['sec']}"]
        lines.append(f"    nsec: {lease['nsec']}")
        avoid = "true" if qos["avoid_ros_namespace_conventions"] else "false"
        lines.append(f"  avoid_ros_namespace_conventions: {avoid}")
    return "\n".join(lines)


def parse_qos_profiles(text: str) -> list[dict[str, Any]]:
    """Inverse of :func:`qos_profiles_yaml` (any rosbag2 QoS YAML); [] for empty text."""
    return [copy.deepcopy(item) for item in _qos_profiles(text)]


@functools.lru_cache(maxsize=256)
def _qos_profiles(text: str) -> tuple[dict[str, Any], ...]:
    """The parsed profiles, once per distinct text: a bag's channels mostly share one (a
    whole evaluation's 492 channels cost 3 s in PyYAML's pure-Python loader)."""
    if not text.strip():
        return ()
    import yaml  # lazy: keeps this module's import fast

    try:  # libyaml's loader when PyYAML was built with it: the same safe subset, in C
        items = yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as exc:
        raise BagError(f"offered_qos_profiles: invalid YAML ({exc})") from None
    return tuple(dict(item) for item in items or [])
