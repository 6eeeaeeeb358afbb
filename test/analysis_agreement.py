"""What dvrk-analyze reports for a scenario's bag is what the scenario's check computed for the
same run: the test suite's scenario tests call :func:`assert_analysis_agrees` on the bags they
record anyway (no run is recorded twice).

For each check kind, the check's numbers that describe the run (not its pass criteria) are
looked up in the analysis of the run's bag, analysed with the check's own thresholds where it
has them (its band, its contact threshold, its smoothing)."""

from __future__ import annotations

import math

from dvrk_impedance.bags import read_bag
from dvrk_impedance.experiments import analyze
from dvrk_impedance.model.robot import default_arm

AXES = "xyz"


def _same(analysed, checked, what: str) -> None:
    if checked is None or analysed is None:
        assert analysed is None and checked is None, f"{what}: analysis {analysed}, check {checked}"
        return
    assert math.isclose(analysed, checked, rel_tol=1e-9, abs_tol=1e-12), (
        f"{what}: dvrk-analyze {analysed!r}, the scenario's check {checked!r}"
    )


def _push(report: dict, axis: str) -> dict:
    pushes = [e for e in report["events"] if e["event"] == "push"]
    assert pushes, f"no push found in {report['arm']}: {report['events']}"
    return pushes[0]["axes"][axis]


def _event(report: dict, kind: str) -> dict:
    found = [e for e in report["events"] if e["event"] == kind]
    assert found, f"no {kind} in {report['arm']}: {[e['event'] for e in report['events']]}"
    return found[0]


def _agree(kind: str, check: dict, row: dict, report: dict, peer: dict | None) -> None:
    """The check's row against the analysis report of its run's arm."""
    label = row["run"]
    if kind == "hold":
        _same(_event(report, "hold")["joint_drift_rad"], row["max_drift_rad"], f"{label} drift")
    elif kind == "tracking":
        for key in ("rms_error_m", "max_error_m"):
            _same(report["tracking"][key], row[key], f"{label} {key}")
    elif kind in ("disturbance", "damping"):
        push = _push(report, check.get("axis", "y"))
        _same(push["peak_deviation_m"], row["peak_deviation_m"], f"{label} peak")
        _same(push["overshoot_ratio"], row["overshoot_ratio"], f"{label} overshoot")
        if kind == "disturbance":
            _same(push["return_settling_time_s"], row["settling_time_s"], f"{label} settling")
        elif "measured_damping_ratio" in row:
            _same(push["damping_ratio"], row["measured_damping_ratio"], f"{label} zeta")
            _same(push["omega_n_rad_s"], row["measured_omega_n_rad_s"], f"{label} omega_n")
            _same(push["fit_damping_ratio"], row["fit_damping_ratio"], f"{label} zeta fit")
        else:
            _same(push["damping_ratio_min"], row["measured_damping_ratio_min"], f"{label} zeta")
    elif kind == "stiffness":
        push = _push(report, check.get("axis", "y"))
        _same(push["force_n"], row["push_n"], f"{label} force")
        _same(push["static_deflection_m"], row["deflection_m"], f"{label} deflection")
        K = row["stiffness_n_per_m"] * row["push_over_k_deflection"]
        _same(push["stiffness_n_per_m"], K, f"{label} stiffness")
    elif kind == "selective":
        for k, axis in enumerate(AXES):
            peak = _push(report, axis)["peak_deviation_m"]
            _same(peak, row["peak_deflection_m"][k], f"{label} peak {axis}")
    elif kind == "gain_sweep":
        _same(report["velocity_noise_m_s"], row["peak_velocity_noise_m_s"], f"{label} noise")
        if "ends_reached" in row:
            steps = _event(report, "setpoint steps")
            assert steps["arrivals"] == row["ends_reached"], (label, steps, row)
            _same(steps["first_arrival_s"], row["first_stroke_s"], f"{label} first stroke")
            _same(steps["completion_time_s"], row["completion_time_s"], f"{label} completion")
        else:
            ramp = _event(report, "setpoint ramp")
            _same(ramp["completion_time_s"], row["completion_time_s"], f"{label} completion")
    elif kind == "obstacle":
        name = check.get("object", "box")
        _same(report["objects_moved_m"][name], row["object_moved_m"], f"{label} moved")
        if "contact_force_max_n" in row:
            peak = _event(report, "contact")["peak_force_n"]
            _same(peak, row["contact_force_max_n"], f"{label} contact")
    elif kind.startswith("teleop"):  # the PSM's contact, as every teleop check reports it
        contact = _event(peer, "contact")
        if "contact_time_s" in row:
            _same(contact["t_on_s"], row["contact_time_s"], f"{label} contact time")
        _same(contact["peak_force_n"], row["peak_contact_n"], f"{label} peak contact")
    else:
        raise AssertionError(f"no agreement defined for check kind {kind!r}")


def assert_accurate(run, report: dict, check: dict) -> None:
    """The issue's accuracy on a damping or stiffness run's analysis: the push's force within
    2 % of the scheduled one; the damping ratio within 0.05 of the commanded one below 1, at
    1.0 reported as 0.9 or more; the stiffness within 2 % of the claimed K."""
    axis = check.get("axis", "y")
    k = AXES.index(axis)
    scheduled = next(e["push"] for e in run.events if "push" in e)[k]
    push = _push(report, axis)
    assert abs(push["force_n"] / scheduled - 1) <= 0.02, (run.label, push)
    if check["kind"] == "damping":
        zeta = float(run.controller["damping_ratio"])
        if zeta < 1:
            assert abs(push["damping_ratio"] - zeta) <= 0.05, (run.label, zeta, push)
        else:
            assert push["damping_ratio"] is None and push["damping_ratio_min"] >= 0.9, push
    elif check["kind"] == "stiffness":
        K = float(run.values.get("stiffness", run.controller["stiffness"][k]))
        assert abs(push["stiffness_n_per_m"] / K - 1) <= 0.02, (run.label, K, push)


def assert_analysis_agrees(scenario, result: dict) -> int:
    """Every run of ``result`` (a :func:`runner.run_scenario` result of ``scenario``, its
    ``runs`` rows and ``bags`` in the scenario's run order): the analysis of its bag gives the
    check's numbers. Returns the number of runs compared."""
    c = scenario.check
    params = {
        "band": c.get("band"),
        "force_min": c.get("contact_min"),
        "smoothing": c.get("smoothing"),
        "steady": c.get("steady"),
    }
    assert len(result["bags"]) == len(result["runs"]) == len(scenario.runs), result
    rows = {row["run"]: row for row in result["runs"]}  # a check may sort its rows
    for run, bag_path in zip(scenario.runs, result["bags"], strict=True):
        row = rows[run.label]
        bag = read_bag(bag_path)
        if run.teleop is None:
            report = analyze.analyze(bag, run.arm, **params)["arms"][run.arm]
            _agree(c["kind"], c, row, report, None)
            if c["kind"] in ("damping", "stiffness"):
                assert_accurate(run, report, c)
            continue
        psm = default_arm(run.teleop.get("psm", "psm"))
        arms = analyze.analyze(bag, None, **params)["arms"]
        _agree(c["kind"], c, row, arms[run.arm], arms[psm])
    return len(scenario.runs)
