"""dvrk-sweep SWEEP [--workers N | --scheduler ADDRESS] [--out DIR]: a scenario over a grid.

A sweep file names a base scenario and a grid of overrides (dotted keys into the scenario
document: `controller.damping_ratio`, `events.0.push`, `robot`); every point of the grid's
product is one scenario run, independent of the others and deterministic (lockstep), so the
points run in parallel on Dask: a LocalCluster of one-thread workers on this machine by
default, or an existing cluster given by its scheduler address. The result is one table
(Markdown and CSV) of metric against parameters and one figure, metric against the sweep's
`x` parameter, one line per value of `series`.

    dvrk-sweep damping_stiffness_mtm            # config/sweeps/damping_stiffness_mtm.yaml
    dvrk-sweep my_sweep.yaml --workers 2 --engine inprocess --out out
    dvrk-sweep damping_stiffness_mtm --scheduler tcp://scheduler-host:8786
"""

from __future__ import annotations

import argparse
import copy
import csv
import itertools
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import yaml

from dvrk_impedance.experiments import scenarios
from dvrk_impedance.experiments.cluster import SINGLE_THREAD_ENV, dask_client
from dvrk_impedance.experiments.scenarios import ScenarioError

EXIT_BAD_INPUT = 2


@dataclass
class Sweep:
    name: str
    title: str
    path: Path
    scenario: Path  # the base scenario file
    quick: bool
    grid: dict[str, list]  # dotted key -> values
    x: str
    series: str | None
    metrics: list[str]

    def points(self) -> list[dict]:
        """Every combination of the grid, in file order (the last key varies fastest)."""
        keys = list(self.grid)
        return [
            dict(zip(keys, combo, strict=True)) for combo in itertools.product(*self.grid.values())
        ]


def load_sweep(name_or_path: str) -> Sweep:
    """Read and check a sweep file completely, before anything runs."""
    path = scenarios.find(name_or_path, folder="sweeps")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: not YAML: {exc}") from None
    if not isinstance(doc, dict):
        raise ScenarioError(f"{path}: expected a mapping")
    for key, kind in (("scenario", str), ("grid", dict), ("metrics", list)):
        if not isinstance(doc.get(key), kind):
            raise ScenarioError(f"{path}: '{key}' missing or not a {kind.__name__}")
    grid = doc["grid"]
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ScenarioError(f"{path}: grid.{key} must be a non-empty list of values")
    x = doc.get("x", next(iter(grid)))
    series = doc.get("series")
    for role, key in (("x", x), ("series", series)):
        if key is not None and key not in grid:
            raise ScenarioError(f"{path}: {role} '{key}' is not a grid key ({list(grid)})")
    base = scenarios.find(doc["scenario"])
    sweep = Sweep(
        name=str(doc.get("name", path.stem)), title=str(doc.get("title", path.stem)),
        path=path, scenario=base, quick=bool(doc.get("quick", False)), grid=grid, x=x,
        series=series, metrics=[str(m) for m in doc["metrics"]],
    )  # fmt: skip
    for point in sweep.points():  # every point must make a valid scenario, before any runs
        document = point_document(sweep, point)
        try:
            scenarios.plan_document(document, path=sweep.path, quick=sweep.quick)
        except ScenarioError as exc:
            raise ScenarioError(f"{path}: point {point}: {exc}") from None
    return sweep


def _set_dotted(doc: dict, key: str, value) -> None:
    parts = key.split(".")
    node = doc
    for part in parts[:-1]:
        node = node[int(part)] if isinstance(node, list) else node.setdefault(part, {})
    last = parts[-1]
    if isinstance(node, list):
        node[int(last)] = copy.deepcopy(value)
    else:
        node[last] = copy.deepcopy(value)


def point_label(point: dict) -> str:
    def short(v):
        return "x".join(f"{x:g}" for x in v) if isinstance(v, list) else f"{v}"

    return "_".join(f"{k.split('.')[-1]}-{short(v)}" for k, v in point.items())


def point_document(sweep: Sweep, point: dict) -> dict:
    """The base scenario's document with one point's overrides."""
    doc = yaml.safe_load(sweep.scenario.read_text())
    if sweep.quick:
        doc = scenarios._merge(doc, doc.get("quick") or {})
        doc.pop("quick", None)
    for key, value in point.items():
        try:
            _set_dotted(doc, key, value)
        except (IndexError, KeyError, TypeError, ValueError):
            raise ScenarioError(
                f"{sweep.path}: grid key '{key}' does not fit {sweep.scenario}"
            ) from None
    doc["name"] = f"{sweep.name}_{point_label(point)}"
    return doc


def run_point(sweep: Sweep, point: dict, index: int, out: Path, engine: str) -> dict:
    """One grid point, run where Dask puts it; returns its parameters and metrics."""
    from dvrk_impedance.experiments import runner

    os.environ.update(SINGLE_THREAD_ENV)
    document = point_document(sweep, point)
    scenario = scenarios.plan_document(document, path=sweep.path, quick=False)
    # Points run at once: each takes its domains a block of 4 further on.
    domains = runner.Domains()
    domains.take(4 * index)
    result = runner.run_scenario(
        scenario, out / "points", domains=domains, bags_dir=out / "bags", log=lambda *_: None,
        engine=engine, keyframes=False,
    )  # fmt: skip
    rows = result["runs"]
    metrics = {
        m: rows[0].get(m) if len(rows) == 1 else [r.get(m) for r in rows] for m in sweep.metrics
    }
    return {"point": point, "passed": result["passed"], "metrics": metrics, "bags": result["bags"]}


def run_sweep(
    sweep: Sweep,
    out: Path,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    engine: str = "inprocess",
    progress=True,
) -> list[dict]:
    """Every point on Dask, in grid order; progress on stderr."""
    from dask.distributed import as_completed

    out.mkdir(parents=True, exist_ok=True)
    points = sweep.points()
    with dask_client(workers, scheduler) as client:
        futures = {
            client.submit(run_point, sweep, p, k, out.resolve(), engine, pure=False): k
            for k, p in enumerate(points)
        }
        results: list[dict | None] = [None] * len(points)
        done = 0
        for future in as_completed(futures):
            k = futures[future]
            results[k] = future.result()
            done += 1
            if progress:
                print(f"  [{done}/{len(points)}] {point_label(points[k])}", file=sys.stderr)
    return results  # type: ignore[return-value]


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ", ".join(_cell(v) for v in value) + "]"
    return str(value)


def write_table(sweep: Sweep, results: list[dict], out: Path) -> tuple[Path, Path]:
    keys = list(sweep.grid)
    header = [*keys, *sweep.metrics, "passed"]
    rows = [
        [*(r["point"][k] for k in keys), *(r["metrics"][m] for m in sweep.metrics), r["passed"]]
        for r in results
    ]
    md = out / f"{sweep.name}.md"
    lines = [
        f"# {sweep.title}",
        "",
        f"Base scenario `{sweep.scenario.stem}`; {len(rows)} points.",
        "",
    ]
    lines += ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    lines += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in rows]
    md.write_text("\n".join(lines) + "\n")
    path_csv = out / f"{sweep.name}.csv"
    with path_csv.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(
            [[json.dumps(v) if isinstance(v, list) else v for v in row] for row in rows]
        )
    return md, path_csv


def write_figure(sweep: Sweep, results: list[dict], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        1, len(sweep.metrics), figsize=(4.5 * len(sweep.metrics), 3.6), squeeze=False
    )
    groups: dict[str, list[dict]] = {}
    for r in results:
        label = _cell(r["point"][sweep.series]) if sweep.series else ""
        groups.setdefault(label, []).append(r)
    for ax, metric in zip(axes[0], sweep.metrics, strict=True):
        for label, rs in groups.items():
            xs = [r["point"][sweep.x] for r in rs]
            ys = [r["metrics"][metric] for r in rs]
            name = f"{sweep.series.split('.')[-1]} = {label}" if sweep.series else None
            ax.plot(xs, ys, "o-", label=name)
        ax.set_xlabel(sweep.x)
        ax.set_ylabel(metric)
        ax.grid(alpha=0.3)
        if sweep.series:
            ax.legend(fontsize=8)
    fig.suptitle(sweep.title, fontsize=10)
    fig.tight_layout()
    path = out / f"{sweep.name}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="dvrk-sweep", description=__doc__.split("\n\n")[0])
    parser.add_argument("sweep", help="a sweep file, or the name of a shipped one")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--workers", type=int, default=2, help="LocalCluster workers (default 2)")
    group.add_argument("--scheduler", help="address of an existing Dask scheduler")
    parser.add_argument("--out", type=Path, default=Path("out"), help="output folder (default out)")
    parser.add_argument(
        "--engine", default="inprocess", help="inprocess (default: fast) or dds (the nodes)"
    )
    args = parser.parse_args(argv)
    try:
        sweep = load_sweep(args.sweep)
    except ScenarioError as exc:
        print(f"dvrk-sweep: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    out = args.out / sweep.name
    t0 = time.monotonic()
    where = args.scheduler or f"LocalCluster, {args.workers} workers"
    print(f"sweep {sweep.name}: {len(sweep.points())} points on {where}")
    results = run_sweep(
        sweep, out, workers=args.workers, scheduler=args.scheduler, engine=args.engine
    )
    md, path_csv = write_table(sweep, results, out)
    figure = write_figure(sweep, results, out)
    print(md.read_text())
    print(f"table: {md}, {path_csv}\nfigure: {figure}\nwall time {time.monotonic() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
