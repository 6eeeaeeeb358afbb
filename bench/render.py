"""Rendering speed: ms per 640x480 MTM frame (dvrk-render's video path, markers and label
included) and the bare MuJoCo render, and /tf building for the simulator's recording.

    .venv/bin/python bench/render.py [--frames 60] [--size 640x480] [--antialias]

Targets: a frame in ~10 ms (the expected speed with Mesa's llvmpipe on a free core); one
/tf message (LinkFrames + CDR) well under the 1 ms control period.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))

FRAME_TARGET_MS = 10.0
TF_TARGET_US = 200.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--size", default="640x480")
    parser.add_argument("--antialias", action="store_true", help="4x MSAA (the strips' setting)")
    args = parser.parse_args()
    width, height = (int(x) for x in args.size.split("x"))

    from world_bags import record

    from dvrk_impedance.model.robot import load
    from dvrk_impedance.viz import playback, render
    from dvrk_impedance.viz.tf import LinkFrames

    robot = load("mtm")
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bench.mcap"
        world = record(bag, robot, arm="MTMR", duration=2.0, move_until=2.0, js_every=10)
        run = playback.open_run(bag)
        drawing = render.Drawing(run, width=width, height=height, antialias=args.antialias)
        times = [run.start + (run.end - run.start) * k / args.frames for k in range(args.frames)]
        drawing.frame(times[0])  # first frame compiles the shaders
        start = time.perf_counter()
        for t in times:
            drawing.frame(t)
        frame_ms = (time.perf_counter() - start) / len(times) * 1e3
        start = time.perf_counter()
        for t in times:
            drawing.playback.pose(t)
            drawing.renderer.update_scene(drawing.playback.data, drawing.camera)
            drawing.renderer.render()
        bare_ms = (time.perf_counter() - start) / len(times) * 1e3
        drawing.close()

    frames = LinkFrames(robot, world.model, base_frame="MTMR_base")
    n = 2000
    start = time.perf_counter()
    for k in range(n):
        frames.cdr(world.data, k)
    tf_us = (time.perf_counter() - start) / n * 1e6

    ratio = frame_ms / FRAME_TARGET_MS
    print(f"frame {width}x{height} (markers, label): {frame_ms:8.1f} ms   "
          f"target {FRAME_TARGET_MS:g} ms   ratio {ratio:.2f}")  # fmt: skip
    print(f"bare MuJoCo render:               {bare_ms:8.1f} ms")
    print(f"/tf message (LinkFrames + CDR):   {tf_us:8.1f} us   target {TF_TARGET_US:g} us"
          f"   ratio {tf_us / TF_TARGET_US:.2f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
