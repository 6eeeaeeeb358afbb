"""Node parameters declared once: a table of `Spec` from which everything else derives.

Pure (no rclpy). A node keeps one tuple of `Spec` (name, type, default, per-variant defaults,
unit, bounds, length, read-only, what a change rebuilds, description); from it come

- the ROS declarations (`dvrk_impedance.ros.declare.declare`: type, ranges, read_only,
  description in each ParameterDescriptor; empty arrays declared with their type),
- the validation (`Spec.check`, `check_all`: type, length, bounds incl. upper bounds, choices,
  each error naming the parameter, the value received and what was expected),
- the one type conversion (`convert`: YAML / rclpy values to the declared type, used by the
  node, `dvrk-gains` and the scenario runner),
- the documentation (`markdown_table`), the command line (`cli`: `--help` and
  `--params-template` answered without creating a node) and `defaults`.

Usage, e.g. for a simulator node::

    SPECS = (
        Spec("physics_dt", Type.DOUBLE, 0.001, "MuJoCo time step", unit="s",
             minimum=0.0, exclusive_minimum=True, maximum=0.01, read_only=True),
        Spec("mode", Type.STRING, "realtime", "pacing", choices=("realtime", "lockstep")),
    )
    code = cli(sys.argv[1:], prog="dvrk-sim", summary="MuJoCo simulator", specs=SPECS)
    if code is not None:
        return code  # help or template printed

Variants: `Spec.variants` maps a variant key (e.g. a robot name) to a default that replaces
`default` for it; `defaults(specs, variant)` and the template take the key. Lengths: an int,
or a name (e.g. "joints") resolved through the `sizes` mapping given to `check`.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import yaml

__all__ = ["Spec", "Type", "check_all", "cli", "convert", "defaults", "markdown_table"]


class Type(enum.IntEnum):
    """Parameter types; the values are rcl_interfaces/msg/ParameterType's."""

    BOOL = 1
    INTEGER = 2
    DOUBLE = 3
    STRING = 4
    BOOL_ARRAY = 6
    INTEGER_ARRAY = 7
    DOUBLE_ARRAY = 8
    STRING_ARRAY = 9

    @property
    def is_array(self) -> bool:
        return self >= Type.BOOL_ARRAY

    @property
    def element(self) -> Type:
        """The element type of an array type (itself for a scalar type)."""
        return Type(self - 5) if self.is_array else self

    @property
    def label(self) -> str:
        return self.name.lower().replace("_", " ")


_PYTHON = {Type.BOOL: bool, Type.INTEGER: int, Type.DOUBLE: float, Type.STRING: str}


def _element(name: str, kind: Type, value):
    if kind is Type.BOOL:
        if isinstance(value, bool):
            return value
    elif kind is Type.STRING:
        if isinstance(value, str):
            return value
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        if kind is Type.DOUBLE:
            return float(value)
        if float(value).is_integer():  # 3.0 is an integer; 3.5 is not
            return int(value)
    raise ValueError(f"{name}: expected {'an' if kind is Type.INTEGER else 'a'} {kind.label}, "
                     f"got {value!r}")  # fmt: skip


def convert(name: str, kind: Type, value):
    """`value` (from YAML, rclpy or Python) as the Python value of type `kind`.

    Numbers widen (an int for a double); nothing else is coerced: a bool is not a number, a
    number not a string. Arrays: any sequence (tuple, list, numpy array) becomes a list; None
    (an empty array in a params file or YAML) becomes []. Raises ValueError naming `name`.
    """
    if not kind.is_array:
        return _element(name, kind, value)
    if value is None:
        return []
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
        raise ValueError(f"{name}: expected a {kind.label} (a list), got {value!r}")
    try:
        return [_element(name, kind.element, v) for v in value]
    except ValueError:
        raise ValueError(f"{name}: expected a {kind.label}, got {_show(value)}") from None


def _show(value) -> str:
    return repr(list(value)) if not isinstance(value, (str, bytes)) else repr(value)


def _fmt(x) -> str:
    if isinstance(x, float):
        return f"{x:g}"
    return str(x)


@dataclass(frozen=True)
class Spec:
    """One parameter.

    name; type (`Type`); default (for the variants not in `variants`); description (one
    line, what it does); unit (e.g. "m/s"; "N/m x3, N m/rad x3" for a mixed vector);
    minimum / maximum: bounds of the value or of each element (one number, or one per
    element for a fixed-length array), None for none; exclusive_minimum: value > minimum;
    length: arrays: an int, or a key of the `sizes` given to `check`, None for any; empty_ok:
    an empty array is accepted (it means "derive it", see the description) whatever the
    length; nonzero: an array must not be (nearly) zero, norm >= 1e-9 (a direction);
    choices: allowed strings; read_only: set at start-up only; rebuilds: what a change
    rebuilds, a word the node defines (its docs and change path read it); variants: variant ->
    default.
    """

    name: str
    type: Type
    default: object
    description: str
    unit: str = ""
    minimum: float | tuple[float, ...] | None = None
    maximum: float | tuple[float, ...] | None = None
    exclusive_minimum: bool = False
    length: int | str | None = None
    empty_ok: bool = False
    nonzero: bool = False
    choices: tuple[str, ...] = ()
    read_only: bool = False
    rebuilds: str = ""
    variants: Mapping[str, object] = field(default_factory=dict)

    def default_for(self, variant: str | None = None):
        """The default for a variant (e.g. a robot), as a fresh value."""
        value = self.variants.get(variant, self.default) if variant else self.default
        return list(value) if isinstance(value, list) else value

    def _bound(self, bound, k):
        if bound is None or isinstance(bound, (int, float)):
            return bound
        return bound[k]

    def _check_number(self, label: str, x, k: int = 0) -> None:
        if not math.isfinite(x):
            raise ValueError(f"{label}: expected a finite number, got {x!r}")
        lo, hi = self._bound(self.minimum, k), self._bound(self.maximum, k)
        unit = f" {self._unit(k)}" if self._unit(k) else ""
        if lo is not None and (x < lo or (self.exclusive_minimum and x == lo)):
            op = ">" if self.exclusive_minimum else ">="
            raise ValueError(f"{label}: expected {op} {_fmt(lo)}{unit}, got {x!r}")
        if hi is not None and x > hi:
            raise ValueError(f"{label}: expected <= {_fmt(hi)}{unit} (upper bound), got {x!r}")

    def _unit(self, k: int) -> str:
        """Unit of element k ("N/m x3, N m/rad x3" -> "N/m" for k < 3)."""
        parts = [p.strip() for p in self.unit.split(",")] if self.unit else []
        if len(parts) > 1:
            flat = []
            for p in parts:
                unit, _, times = p.rpartition(" x")
                flat += [unit] * int(times) if times.isdigit() else [p]
            return flat[k] if k < len(flat) else ""
        return self.unit

    def check(self, value, sizes: Mapping[str, int] | None = None):
        """The value converted to this parameter's type and validated; ValueError naming the
        parameter, the value received and what was expected."""
        value = convert(self.name, self.type, value)
        if self.type.is_array:
            return self._check_array(value, sizes or {})
        if self.choices and value not in self.choices:
            raise ValueError(
                f"{self.name}: expected one of {', '.join(self.choices)}, got {value!r}"
            )
        if self.type in (Type.INTEGER, Type.DOUBLE):
            self._check_number(self.name, value)
        return value

    def _check_array(self, value: list, sizes: Mapping[str, int]) -> list:
        if not value and self.empty_ok:
            return value
        size = sizes.get(self.length) if isinstance(self.length, str) else self.length
        if size is not None and len(value) != size:
            raise ValueError(
                f"{self.name}: expected {size} values{' (or [])' if self.empty_ok else ''}, "
                f"got {len(value)}: {value!r}"
            )
        if self.type.element in (Type.INTEGER, Type.DOUBLE):
            for k, x in enumerate(value):
                self._check_number(f"{self.name}[{k}]", x, k)
            if self.nonzero and math.hypot(*value) < 1e-9:
                raise ValueError(f"{self.name}: expected a non-zero vector, got {value!r}")
        if self.choices:
            bad = [v for v in value if v not in self.choices]
            if bad:
                raise ValueError(f"{self.name}: {bad!r} not in {', '.join(self.choices)}")
        return value

    # --- documentation ---------------------------------------------------------------------

    def bounds_text(self) -> str:
        """The bounds as written in the docs: "[0, 1e+05] N/m x3; [0, 1e+04] N m/rad x3"."""
        if self.choices:
            return " / ".join(self.choices)
        if self.minimum is None and self.maximum is None:
            return ""
        lo, hi = self.minimum, self.maximum
        if isinstance(lo, tuple) or isinstance(hi, tuple):
            n = len(lo if isinstance(lo, tuple) else hi)
            groups = []  # runs of equal (lo, hi, unit)
            for k in range(n):
                item = (self._bound(lo, k), self._bound(hi, k), self._unit(k))
                if groups and groups[-1][0] == item:
                    groups[-1][1] += 1
                else:
                    groups.append([item, 1])
            return "; ".join(
                f"{self._interval(a, b)}{' ' + u if u else ''} x{count}"
                for (a, b, u), count in groups
            )
        return self._interval(lo, hi)

    def _interval(self, lo, hi) -> str:
        left = "(" if self.exclusive_minimum else "["
        right = "]" if hi is not None else ")"
        return f"{left}{_fmt(lo) if lo is not None else '-inf'}, {_fmt(hi) if hi is not None else 'inf'}{right}"  # noqa: E501


# The nodes of the control loop (simulator, controller, teleoperation) each list this one.
REALTIME_PRIORITY = Spec(
    "realtime_priority", Type.INTEGER, 0,
    "SCHED_FIFO priority of the node's threads, as the dVRK's and ros2_control's loops run "
    "(needs root or an rtprio limit; else a warning); 0: the OS's normal scheduling",
    "", 0, 99, read_only=True,
)  # fmt: skip


def defaults(specs: Iterable[Spec], variant: str | None = None) -> dict:
    """Parameter name -> default for a variant."""
    return {s.name: s.default_for(variant) for s in specs}


def check_all(specs: Iterable[Spec], values: Mapping, sizes: Mapping[str, int] | None = None):
    """Every spec's value of `values` checked (see `Spec.check`): a new dict, or the first
    ValueError. Names in `values` without a spec are refused too."""
    table = {s.name: s for s in specs}
    unknown = sorted(set(values) - set(table))
    if unknown:
        raise ValueError(f"{unknown[0]}: no such parameter (known: {', '.join(table)})")
    return {name: table[name].check(v, sizes) for name, v in values.items()}


def _yaml_value(value) -> str:
    return (
        yaml.safe_dump(value, default_flow_style=True, width=1000)
        .strip()
        .removesuffix("...")
        .strip()
    )


def _doc_value(value) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, bool):
        return str(value).lower()
    if value == "":
        return "''"
    return _fmt(value)


def markdown_table(specs: Sequence[Spec], variants: Sequence[str] = ()) -> str:
    """The README table: name, type, default (and per-variant defaults), unit, bounds,
    on change, meaning."""
    header = ["parameter", "type", "default", "unit", "bounds", "on change", "meaning"]
    rows = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    for s in specs:
        default = _doc_value(s.default)
        for v in variants:
            if v in s.variants:
                default += f"; {v}: {_doc_value(s.variants[v])}"
        length = f" ({s.length})" if s.length is not None else ""
        change = "read-only" if s.read_only else (s.rebuilds or "next cycle")
        cells = [f"`{s.name}`", s.type.label + length, default, s.unit, s.bounds_text(), change,
                 s.description]  # fmt: skip
        rows.append("| " + " | ".join(c.replace("|", "/") for c in cells) + " |")
    return "\n".join(rows) + "\n"


def params_template(specs: Sequence[Spec], variant: str | None = None, node: str = "/**") -> str:
    """A params file (`--params-file`) holding every default of the variant, commented."""
    lines = [f"{node}:", "  ros__parameters:"]
    for s in specs:
        lines.append(f"    # {_summary(s)}")
        lines.append(f"    {s.name}: {_yaml_value(s.default_for(variant))}")
    return "\n".join(lines) + "\n"


def _summary(s: Spec) -> str:
    """ "description [unit], bounds (read-only)": units once, in the bounds of mixed vectors."""
    mixed = isinstance(s.minimum, tuple) or isinstance(s.maximum, tuple)
    text = s.description + (f" [{s.unit}]" if s.unit and not mixed else "")
    text += f", {s.bounds_text()}" if s.bounds_text() and not s.choices else ""
    text += f": {s.bounds_text()}" if s.choices else ""
    return text + (" (read-only)" if s.read_only else "")


def help_text(prog: str, summary: str, specs: Sequence[Spec], variants: Sequence[str] = ()) -> str:
    """Usage, the ROS arguments taken and the parameters, for `prog --help`."""
    lines = [
        f"usage: {prog} [-h] [--params-template [VARIANT]] [--ros-args ...]",
        "",
        summary,
        "",
        "options:",
        "  -h, --help            this text",
        "  --params-template [V]  print a params file with every default"
        + (f" (V: {', '.join(variants)})" if variants else ""),
        "",
        "ROS arguments (after --ros-args):",
        "  -p NAME:=VALUE        set a parameter",
        "  --params-file FILE    parameters from a YAML file (see --params-template)",
        "  -r FROM:=TO           remap a name (e.g. __ns:=/left)",
        "  --log-level LEVEL     debug, info, warn, error",
        "",
        "parameters (name: type = default [unit] bounds):",
    ]
    for s in specs:
        mixed = isinstance(s.minimum, tuple) or isinstance(s.maximum, tuple)
        unit = f" [{s.unit}]" if s.unit and not mixed else ""
        text = s.bounds_text()
        bounds = f", one of {text}" if s.choices else (f" in {text}" if text else "")
        ro = " (read-only)" if s.read_only else ""
        length = f" ({s.length})" if s.length is not None else ""
        lines.append(
            f"  {s.name}: {s.type.label}{length} = {_doc_value(s.default)}{unit}{bounds}{ro}"
        )
        lines.append(f"      {s.description}")
        for v in variants:
            if v in s.variants:
                lines.append(f"      default for {v}: {_doc_value(s.variants[v])}")
    return "\n".join(lines) + "\n"


def cli(
    argv: Sequence[str],
    *,
    prog: str,
    summary: str,
    specs: Sequence[Spec],
    variants: Sequence[str] = (),
    out=None,
) -> int | None:
    """Answer `-h`/`--help` and `--params-template [VARIANT]` (before any `--ros-args`):
    print and return the exit code (0, or 2 for an unknown variant). None: nothing asked,
    start the node. `out`: a file (default sys.stdout)."""
    import sys

    out = out or sys.stdout
    args = list(argv)
    own = args[: args.index("--ros-args")] if "--ros-args" in args else args
    if "-h" in own or "--help" in own:
        out.write(help_text(prog, summary, specs, variants))
        return 0
    if "--params-template" in own:
        rest = own[own.index("--params-template") + 1 :]
        variant = rest[0] if rest and not rest[0].startswith("-") else None
        if variant is not None and variants and variant not in variants:
            print(f"{prog}: unknown variant {variant!r} (one of {', '.join(variants)})",
                  file=sys.stderr)  # fmt: skip
            return 2
        out.write(params_template(specs, variant))
        return 0
    return None
