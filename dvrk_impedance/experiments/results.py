"""What `dvrk-run` prints and writes of evaluated scenarios: the verdict of one, the
RESULTS.md table of many (pure formatting, no runs)."""

from __future__ import annotations

from pathlib import Path


def _number(value):
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ", ".join(_number(v) for v in value) + "]"
    return str(value)


def verdict(result: dict) -> str:
    lines = [result["summary"], ""] if result.get("summary") else []
    lines.append(
        f"{'PASS' if result['passed'] else 'FAIL'}  {result['scenario']}: {result['title']}"
    )
    lines.append(
        "  criteria: " + ", ".join(f"{k} {_number(v)}" for k, v in result["criteria"].items())
    )
    for row in result["runs"]:
        lines.append("  " + ", ".join(f"{k} {_number(v)}" for k, v in row.items()))
    lines.append(f"  figure: {result['figure']}")
    if result.get("keyframes"):
        lines.append(f"  keyframes: {', '.join(result['keyframes'])}")
    if result.get("plots"):
        lines.append(f"  plots: {', '.join(result['plots'])}")
    return "\n".join(lines)


def _relative(path: str, out: Path) -> Path:
    return Path(path).relative_to(out.resolve()) if Path(path).is_absolute() else Path(path)


def results_table(results: list[dict], out: Path, engine: str = "dds") -> Path:
    how = {
        "dds": "simulator and controller as processes over DDS, in lockstep",
        "inprocess": "the in-process engine: the same world and controller core, one process",
        "python": "the in-process engine on the Python reference of the controller",
    }[engine]
    lines = [
        "# Results of `dvrk-run --all`",
        "",
        f"Engine: {engine} ({how}). Each figure is followed by the run's keyframes.",
        "",
        "| scenario | claim | verdict | measured | figure |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in results:
        measured = "; ".join(
            ", ".join(f"{k} {_number(v)}" for k, v in row.items() if k != "run")
            for row in r["runs"][:4]
        )
        if len(r["runs"]) > 4:
            measured += f"; ... ({len(r['runs'])} runs)"
        images = [f"![{r['scenario']}]({_relative(r['figure'], out)})"]
        images += [f"![keyframes]({_relative(k, out)})" for k in (r.get("keyframes") or [])[:2]]
        verdict = "pass" if r["passed"] else "FAIL"
        row = [r["scenario"], r["title"], verdict, measured, " ".join(images)]
        lines.append("| " + " | ".join(row) + " |")
    papers = [r for r in results if r.get("paper")]
    if papers:
        lines += ["", "## Against the original work", ""]
        lines += [f"- **{r['scenario']}**: {r['paper']}" for r in papers]
    path = out / "RESULTS.md"
    path.write_text("\n".join(lines) + "\n")
    return path
