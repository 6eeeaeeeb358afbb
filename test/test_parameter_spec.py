"""The generic parameter specification: conversion, validation with bounds, docs, CLI."""

import io

import pytest
import yaml

from dvrk_impedance.parameter_spec import Spec, Type, check_all, cli, convert, defaults

GAIN = Spec(
    "stiffness", Type.DOUBLE_ARRAY, [200.0] * 3 + [0.2] * 3, "K", "N/m x3, N m/rad x3",
    0.0, (1e5,) * 3 + (1e4,) * 3, length=6, variants={"kuka": [1500.0] * 6},
)  # fmt: skip
JOINTS = Spec("joint_stiffness", Type.DOUBLE_ARRAY, [], "Kp", "N m/rad", 0.0, 1e5,
              length="joints", empty_ok=True)  # fmt: skip
SPEED = Spec("speed", Type.DOUBLE, 0.05, "cruise", "m/s", 0.0, 2.0, exclusive_minimum=True)
LOOPS = Spec("loops", Type.INTEGER, 1, "loops", "", 1, 100)
MODE = Spec("mode", Type.STRING, "a", "mode", choices=("a", "b"), read_only=True)
FLAG = Spec("flag", Type.BOOL, True, "flag")
DIRECTION = Spec("direction", Type.DOUBLE_ARRAY, [1.0, 0.0, 0.0], "dir", length=3, nonzero=True)
SPECS = (GAIN, JOINTS, SPEED, LOOPS, MODE, FLAG, DIRECTION)


def test_convert_widens_numbers_and_nothing_else():
    assert convert("x", Type.DOUBLE, 1) == 1.0 and isinstance(convert("x", Type.DOUBLE, 1), float)
    assert convert("x", Type.DOUBLE_ARRAY, (1, 2.5)) == [1.0, 2.5]
    assert convert("x", Type.DOUBLE_ARRAY, None) == []
    assert convert("x", Type.INTEGER, 3.0) == 3
    for kind, bad in [
        (Type.DOUBLE, True),
        (Type.DOUBLE, "1"),
        (Type.INTEGER, 3.5),
        (Type.BOOL, 1),
        (Type.STRING, 1),
        (Type.DOUBLE_ARRAY, "abc"),
        (Type.DOUBLE_ARRAY, [1.0, "x"]),
        (Type.DOUBLE_ARRAY, 1.0),
    ]:
        with pytest.raises(ValueError, match=r"^x: expected"):
            convert("x", kind, bad)


@pytest.mark.parametrize(
    ("spec", "value", "fragment"),
    [
        (GAIN, [1e300] * 6, "stiffness[0]: expected <= 100000 N/m (upper bound)"),
        (GAIN, [1.0] * 3 + [2e4] * 3, "stiffness[3]: expected <= 10000 N m/rad"),
        (GAIN, [-1.0] + [1.0] * 5, "stiffness[0]: expected >= 0"),
        (GAIN, [1.0] * 5, "expected 6 values, got 5"),
        (GAIN, [float("nan")] * 6, "finite"),
        (JOINTS, [1.0] * 3, "expected 7 values (or [])"),
        (SPEED, 0.0, "speed: expected > 0 m/s"),
        (SPEED, 3.0, "upper bound"),
        (LOOPS, 0, "loops: expected >= 1"),
        (MODE, "c", "mode: expected one of a, b"),
        (DIRECTION, [0.0, 0.0, 0.0], "non-zero"),
    ],
)
def test_check_refuses_with_the_reason(spec, value, fragment):
    with pytest.raises(ValueError) as err:
        spec.check(value, {"joints": 7})
    assert fragment in str(err.value)


def test_check_all_and_defaults():
    values = check_all(SPECS, defaults(SPECS, "kuka"), {"joints": 7})
    assert values["stiffness"] == [1500.0] * 6 and values["joint_stiffness"] == []
    assert defaults(SPECS)["stiffness"] == GAIN.default
    assert check_all(SPECS, {"joint_stiffness": [1] * 7}, {"joints": 7}) == {
        "joint_stiffness": [1.0] * 7
    }
    with pytest.raises(ValueError, match="nope: no such parameter"):
        check_all(SPECS, {"nope": 1})


def test_template_is_a_params_file_with_every_default():
    out = io.StringIO()
    assert cli(["--params-template", "kuka"], prog="p", summary="s", specs=SPECS, out=out) == 0
    params = yaml.safe_load(out.getvalue())["/**"]["ros__parameters"]
    assert list(params) == [s.name for s in SPECS]
    assert params["stiffness"] == [1500.0] * 6 and params["joint_stiffness"] == []
    assert check_all(SPECS, params, {"joints": 7}) == params


def test_help_lists_every_parameter_and_the_ros_arguments():
    out = io.StringIO()
    assert cli(["-h"], prog="p", summary="does things", specs=SPECS, out=out) == 0
    text = out.getvalue()
    assert text.startswith("usage: p") and "--params-file" in text and "does things" in text
    assert "stiffness: double array (6) = [200, 200, 200, 0.2, 0.2, 0.2]" in text
    assert "mode: string = a, one of a / b (read-only)" in text
    assert "speed: double = 0.05 [m/s] in (0, 2]" in text
    assert cli(["--ros-args", "-p", "x:=1"], prog="p", summary="", specs=SPECS) is None
    assert cli(["--ros-args", "-h"], prog="p", summary="", specs=SPECS) is None  # rclpy's -h
