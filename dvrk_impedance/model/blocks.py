"""Typed access to the blocks of an ADF YAML file: numbers, vectors, axes, poses, each error
naming the file, the block and the key. Duplicate YAML keys are errors, not silently dropped."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml

from dvrk_impedance.model.mechanism import DescriptionError, transform

_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")


class UniqueKeyLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """SafeLoader that refuses duplicate keys (PyYAML silently keeps the last one); on
    libyaml's parser where PyYAML has it (its wheels do): a mesh-rich ADF file parses in a
    tenth of the pure-Python parser's time, and every run, check and drawing loads its robot."""


def _construct_mapping(loader, node, deep=False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        seen.add(key)
    return yaml.constructor.SafeConstructor.construct_mapping(loader, node, deep)


UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


class Reader:
    """Typed access to one block, every error naming the file, the block and the key."""

    def __init__(self, path: Path, block: str, node):
        if not isinstance(node, dict):
            raise DescriptionError(
                path, block, None, f"expected a mapping, got {type(node).__name__}"
            )
        self.path, self.block, self.node = path, block, node

    def error(self, key, problem):
        return DescriptionError(self.path, self.block, key, problem)

    def has(self, key):
        return self.node.get(key) is not None

    def number(self, key, default=None, *, node=None, label=None, minimum=None):
        """A finite number (default when absent; none: required), at least `minimum`."""
        node = self.node if node is None else node
        label = label or key
        value = node.get(key, default) if isinstance(node, dict) else None
        if value is None:
            if default is None:
                raise self.error(label, "missing (a number is required)")
            value = default
        if isinstance(value, str) and _NUMBER.fullmatch(value.strip()):
            value = float(value)  # YAML 1.1 reads "4e-05" as a string; yaml-cpp (AMBF) does not
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(label, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            raise self.error(label, f"expected a finite number, got {value!r}")
        if minimum is not None and value < minimum:
            raise self.error(label, f"must be >= {minimum:g}, got {value:g}")
        return float(value)

    def vector(self, key, names=("x", "y", "z"), default=None):
        node = self.node.get(key)
        if node is None:
            if default is None:
                raise self.error(key, f"missing (expected {{{', '.join(names)}}})")
            return np.array(default, dtype=float)
        if not isinstance(node, dict):
            raise self.error(key, f"expected a mapping {{{', '.join(names)}}}, got {node!r}")
        return np.array([self.number(n, 0.0, node=node, label=f"{key}.{n}") for n in names])

    def axis(self, key):
        a = self.vector(key)
        n = np.linalg.norm(a)
        if n < 1e-9:
            raise self.error(key, f"axis has zero length: {a.tolist()}")
        return a / n

    def pose(self, key):
        """(4,4) from a {position, orientation {r, p, y}} block; identity when absent."""
        node = self.node.get(key)
        if node is None:
            return np.eye(4)
        sub = Reader(self.path, f"{self.block}: {key}", node)
        p = sub.vector("position", default=(0.0, 0.0, 0.0))
        rpy = sub.vector("orientation", names=("r", "p", "y"), default=(0.0, 0.0, 0.0))
        return transform(pin.rpy.rpyToMatrix(*rpy), p)

    def body_ref(self, key):
        ref = self.node.get(key)
        if not isinstance(ref, str) or not ref.strip():
            raise self.error(key, f"expected a body reference 'BODY <name>', got {ref!r}")
        return ref.strip()
