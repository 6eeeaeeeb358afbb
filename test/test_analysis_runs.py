"""dvrk-analyze on recorded runs at gains other than the shipped scenarios' (copies of
damping_mtm and stiffness_sweep with another stiffness, damping ratios and push, written to
tmp_path and run in-process): the damping ratio, stiffness and force it reports against what
was commanded and applied; the same bag stripped of the simulator's topics, as a real arm's
would be; and the bad input it refuses (exit 2, one line naming what is missing)."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
import yaml
from analysis_agreement import assert_accurate, assert_analysis_agrees
from rosbags.typesys import Stores, get_typestore

from dvrk_impedance.bags import BagWriter, read_bag
from dvrk_impedance.experiments import analyze, scenarios
from dvrk_impedance.experiments.runner import executable, run_scenario

TS = get_typestore(Stores.ROS2_JAZZY)


def _record(tmp_path, name: str, edit) -> tuple:
    """A shipped scenario (quick) with its document changed by ``edit``, run in-process."""
    doc = yaml.safe_load(scenarios.find(name).read_text())
    edit(doc)
    path = tmp_path / f"{name}_other.yaml"
    path.write_text(yaml.safe_dump(doc))
    scenario = scenarios.plan(path, quick=True)
    result = run_scenario(
        scenario, tmp_path, bags_dir=tmp_path / "bags", log=lambda _: None, engine="inprocess",
        keyframes=False,
    )  # fmt: skip
    return scenario, result


@pytest.fixture(scope="module")
def damping_run(tmp_path_factory):
    """damping_mtm at K 250 N/m (shipped: 400), zeta 0.5, 0.7, 1.0, a 1.5 N push for 0.15 s
    (shipped: 2 N for 0.2 s)."""

    def edit(doc):
        doc.update(duration=1.6, events=[{"at": 0.4, "push": [0.0, 1.5, 0.0]},
                                         {"at": 0.55, "push": [0.0, 0.0, 0.0]}])  # fmt: skip
        doc["controller"]["stiffness"] = [250.0, 250.0, 250.0, 0.2, 0.2, 0.2]
        doc["runs"] = [{"label": f"zeta{z}", "controller": {"damping_ratio": z}}
                       for z in (0.5, 0.7, 1.0)]  # fmt: skip

    return _record(tmp_path_factory.mktemp("damping"), "damping_mtm", edit)


@pytest.fixture(scope="module")
def stiffness_run(tmp_path_factory):
    """stiffness_sweep at K 150 and 300 N/m (shipped: 100, 200, 400) under a 1.5 N push."""

    def edit(doc):
        doc.update(duration=2.5, events=[{"at": 0.5, "push": [0.0, 1.5, 0.0]}])
        doc["runs"] = [{"label": f"K{k}", "controller": {"stiffness": [400.0, k, 400.0, 0.2, 0.2,
                        0.2]}} for k in (150.0, 300.0)]  # fmt: skip

    return _record(tmp_path_factory.mktemp("stiffness"), "stiffness_sweep", edit)


def test_damping_ratio_at_other_gains(damping_run):
    scenario, result = damping_run
    assert assert_analysis_agrees(scenario, result) == 3  # and assert_accurate on each run
    reports = [analyze.analyze(read_bag(b))["arms"]["MTMR"] for b in result["bags"]]
    pushes = [next(e for e in r["events"] if e["event"] == "push") for r in reports]
    y = [p["axes"]["y"] for p in pushes]
    print([(a.get("damping_ratio"), a.get("omega_n_rad_s"), a["overshoot_ratio"]) for a in y])
    assert [a["kind"] for a in y] == ["pulse push"] * 3
    assert abs(y[0]["damping_ratio"] - 0.5) <= 0.05 and abs(y[1]["damping_ratio"] - 0.7) <= 0.05
    assert y[2]["damping_ratio"] is None and y[2]["damping_ratio_min"] == 0.9
    assert "no overshoot" in y[2]["model"] and "first swing" in y[0]["model"]
    for p in pushes:  # the push as the simulator applied it, not measured_cf (zero here)
        assert p["force_topic"] == "/MTMR/sim/applied_wrench"
        assert p["t_on_s"] == pytest.approx(0.4, abs=1.5e-3)
        assert p["t_off_s"] == pytest.approx(0.55, abs=1.5e-3)
        assert abs(p["axes"]["y"]["force_n"] / 1.5 - 1) <= 0.02


def test_stiffness_at_other_gains(stiffness_run):
    scenario, result = stiffness_run
    assert assert_analysis_agrees(scenario, result) == 2
    for run, bag in zip(scenario.runs, result["bags"], strict=True):
        report = analyze.analyze(read_bag(bag))["arms"]["MTMR"]
        assert_accurate(run, report, scenario.check)
        y = next(e for e in report["events"] if e["event"] == "push")["axes"]["y"]
        assert y["kind"] == "sustained push" and y["model"].startswith("static deflection")
        K = run.controller["stiffness"][1]
        # independent of the analysis: the push over K, against the tip's own displacement
        tip = read_bag(bag).topic("/MTMR/measured_cp")
        moved = np.mean(tip.position[-400:-1, 1]) - np.mean(tip.position[450:500, 1])
        assert y["static_deflection_m"] == pytest.approx(moved, rel=1e-3)
        assert y["static_deflection_m"] == pytest.approx(1.5 / K, rel=0.02)


REAL_ARM = {  # what a real dVRK arm's bag has: its CRTK topics (no simulator topics)
    "/MTMR/measured_js": "/MTMR/measured_js",
    "/MTMR/measured_cp": "/MTMR/measured_cp",
    "/MTMR/measured_cv": "/MTMR/measured_cv",
    "/MTMR/servo_jf": "/MTMR/servo_jf",
    "/MTMR/controller/setpoint_cp": "/MTMR/setpoint_cp",
}


def _wrench_cdr(stamp: float, force) -> bytes:
    T = TS.types
    sec, nanosec = divmod(round(stamp * 1e9), 10**9)
    header = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id="MTMR_base"
    )
    wrench = T["geometry_msgs/msg/Wrench"](
        force=T["geometry_msgs/msg/Vector3"](*map(float, force)),
        torque=T["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0),
    )
    cls = T["geometry_msgs/msg/WrenchStamped"]
    return bytes(TS.serialize_cdr(cls(header=header, wrench=wrench), cls.__msgtype__))


def _real_arm_bag(source, path, *, push_in_measured_cf: bool) -> None:
    """``source``'s CRTK topics only; measured_cf either the simulator's (contact only: zero
    here) or carrying the push, as a real arm's force estimate would."""
    bag = read_bag(source)
    with BagWriter(path) as out:
        for old, new in REAL_ARM.items():
            out.add_topic(new, bag.topics[old].msg_type)
            for m in bag.raw_messages(old):
                out.write(new, m.data, m.log_time)
        out.add_topic("/MTMR/spatial/measured_cf", "geometry_msgs/msg/WrenchStamped")
        if not push_in_measured_cf:
            for m in bag.raw_messages("/MTMR/spatial/measured_cf"):
                out.write("/MTMR/spatial/measured_cf", m.data, m.log_time)
            return
        js = bag.topic("/MTMR/measured_js")
        w = bag.topic("/MTMR/sim/applied_wrench")
        for stamp, log_ns in zip(js.stamp, js.t_ns, strict=True):
            k = np.searchsorted(np.maximum(w.stamp, w.t), stamp, side="right") - 1
            force = w.force[k] if k >= 0 else np.zeros(3)
            out.write("/MTMR/spatial/measured_cf", _wrench_cdr(stamp, force), int(log_ns))


def test_a_real_arms_bag_gets_what_its_topics_allow(damping_run, tmp_path):
    _, result = damping_run
    sim = analyze.analyze(read_bag(result["bags"][0]))["arms"]["MTMR"]
    plain, pushed = tmp_path / "real.mcap", tmp_path / "real_pushed.mcap"
    _real_arm_bag(result["bags"][0], plain, push_in_measured_cf=False)
    _real_arm_bag(result["bags"][0], pushed, push_in_measured_cf=True)

    report = analyze.analyze(read_bag(plain))["arms"]["MTMR"]
    assert report["force_source"]["topic"] == "/MTMR/spatial/measured_cf"
    assert report["tracking"] == sim["tracking"]  # the arm's own setpoint_cp
    assert [e["event"] for e in report["events"]] == ["hold"]  # measured_cf saw no push
    for metric in ("stiffness", "damping_ratio"):
        assert report["unavailable"][metric] == "no push in the bag", report["unavailable"]

    report = analyze.analyze(read_bag(pushed))["arms"]["MTMR"]
    push = next(e for e in report["events"] if e["event"] == "push")
    assert push["force_topic"] == "/MTMR/spatial/measured_cf"
    simulated = next(e for e in sim["events"] if e["event"] == "push")["axes"]["y"]
    for key in ("peak_deviation_m", "overshoot_ratio", "damping_ratio", "force_n"):
        assert push["axes"]["y"][key] == pytest.approx(simulated[key], rel=1e-9), key
    assert "damping_ratio" not in report["unavailable"]

    text = subprocess.run([*executable("dvrk-analyze"), str(plain)], capture_output=True,
                          text=True, timeout=60)  # fmt: skip
    assert text.returncode == 0, text.stderr
    assert "not computed: stiffness: no push in the bag" in text.stdout


def _refused(*args) -> str:
    out = subprocess.run([*executable("dvrk-analyze"), *map(str, args)], capture_output=True,
                         text=True, timeout=60)  # fmt: skip
    assert out.returncode == 2 and out.stdout == "", (out.returncode, out.stdout, out.stderr)
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1
    return out.stderr


def test_bad_input_names_what_is_missing(damping_run, tmp_path):
    _, result = damping_run
    bag = result["bags"][0]
    said = _refused(bag, "--arm", "PSM9")
    assert "/PSM9/measured_js" in said and "/PSM9/measured_cp" in said and "MTMR" in said
    cut = tmp_path / "cut.mcap"
    data = open(bag, "rb").read()
    cut.write_bytes(data[: len(data) // 2])
    said = _refused(cut)
    assert "cut short" in said and f"dvrk-reindex {cut}" in said
    done = subprocess.run([*executable("dvrk-analyze"), str(cut), "--truncated-ok", "--json"],
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["summary"]["truncated"]
    no_arm = tmp_path / "no_arm.mcap"
    with BagWriter(no_arm) as out:
        out.add_topic("/MTMR/measured_cv", "geometry_msgs/msg/TwistStamped")
    said = _refused(no_arm)
    assert "no arm to analyse" in said and "/MTMR/measured_cv" in said
