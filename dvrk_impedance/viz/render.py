"""dvrk-render BAG [-o OUT.mp4] [--strip OUT.png]: a recorded run drawn by MuJoCo, headless.

The bag's `measured_js` (and the scene objects' `/sim/<object>/measured_cp`) are replayed
through the robot's MuJoCo model (`viz.playback`) and drawn offscreen (EGL; Mesa's software
renderer where there is no GPU) with the target trajectory (`setpoint_cp`), the tip's path, the
applied push and the contact force as markers and the time on every frame. The MP4 is H.264
(PyAV's own ffmpeg); the keyframe strip is six frames at the run's events (`keyframes`).

    dvrk-render bags/disturbance_mtm_run_20260101_120000.mcap -o run.mp4 --strip run.png
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from dvrk_impedance.viz import playback as pb
from dvrk_impedance.viz.drawing import (  # noqa: F401 - re-exported for dvrk-render's users
    LABEL_HEIGHT,
    Drawing,
    RenderUnavailable,
    check_gl,
)
from dvrk_impedance.viz.events import keyframes

__all__ = [
    "RenderUnavailable",
    "check_gl",
    "Drawing",
    "render_video",
    "render_strip",
    "scenario_strips",
    "main",
]

EXIT_BAD_INPUT, EXIT_NO_GL = 2, 3
MAX_STRIPS = 4  # keyframe strips per scenario (a sweep of twenty runs needs no twenty)


class _Progress:
    """A one-line progress bar on stderr (rewritten in place on a terminal)."""

    def __init__(self, total: int, what: str):
        self.total, self.what = total, what
        self.tty = sys.stderr.isatty()
        self.start = time.perf_counter()
        self.shown = -1

    def update(self, done: int) -> None:
        percent = 100 * done // max(self.total, 1)
        if percent == self.shown or (not self.tty and percent % 10 and done != self.total):
            return
        self.shown = percent
        elapsed = time.perf_counter() - self.start
        bar = "#" * (percent // 5) + "-" * (20 - percent // 5)
        line = (
            f"{self.what} [{bar}] {percent:3d}% {done}/{self.total} frames, "
            f"{elapsed / max(done, 1) * 1e3:.1f} ms/frame"
        )
        print(("\r" if self.tty else "") + line, end="" if self.tty else "\n", file=sys.stderr)
        if self.tty and done == self.total:
            print(file=sys.stderr)


def render_video(
    bag_path, out_mp4, *, size=(640, 480), fps: float = 30.0, robot=None, scene=None,
    arm=None, progress: bool = True, run: pb.Run | None = None,
) -> dict:  # fmt: skip
    """Write the run as an H.264 MP4; returns {frames, width, height, fps, ms_per_frame}."""
    import av

    width, height = _even_size(size)
    run = run or pb.open_run(bag_path, robot=robot, scene=scene, arm=arm)
    times = np.arange(run.start, run.end + 0.5 / fps, 1.0 / fps)
    drawing = Drawing(run, width=width, height=height)
    bar = _Progress(len(times), f"render {Path(out_mp4).name}") if progress else None
    spent = 0.0
    try:
        with av.open(str(out_mp4), mode="w") as container:
            stream = container.add_stream("libx264", rate=round(fps))
            stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
            stream.options = {"crf": "18", "preset": "veryfast"}
            for k, t in enumerate(times):
                t0 = time.perf_counter()
                image = drawing.frame(float(t))
                spent += time.perf_counter() - t0
                frame = av.VideoFrame.from_ndarray(image, format="rgb24")
                container.mux(stream.encode(frame))
                if bar:
                    bar.update(k + 1)
            container.mux(stream.encode(None))
    finally:
        drawing.close()
    return {
        "frames": len(times), "width": width, "height": height, "fps": fps,
        "ms_per_frame": spent / max(len(times), 1) * 1e3,
    }  # fmt: skip


def render_strip(
    bag_path, out_png, *, size=(400, 300), count: int = 6, robot=None, scene=None, arm=None,
    run: pb.Run | None = None,
) -> Path:  # fmt: skip
    """Six frames of the run at its events (`keyframes`), side by side, as a PNG."""
    from PIL import Image

    width, height = _even_size(size)
    run = run or pb.open_run(bag_path, robot=robot, scene=scene, arm=arm)
    drawing = Drawing(run, width=width, height=height, antialias=True)
    try:
        frames = [drawing.frame(t, label) for t, label in keyframes(run, count)]
    finally:
        drawing.close()
    strip = np.concatenate(frames, axis=1)
    out = Path(out_png)
    # zlib level 3, not 6: the strip's encoding takes 20 ms instead of 35 for 12 % more bytes.
    Image.fromarray(strip).save(out, compress_level=3)
    return out


def scenario_strips(runs, bags, folder, *, log=print, most: int = MAX_STRIPS) -> list[str]:
    """Keyframe strip `<label>_keyframes.png` in `folder` of a scenario's first `most` runs
    (their `robot`, `scene`, `arm`) from their bags; where nothing can be drawn (no GL here,
    a bag that cannot be replayed) says why through `log` and goes on."""
    written = []
    for run, bag in list(zip(runs, bags, strict=True))[:most]:
        out = Path(folder) / f"{run.label}_keyframes.png"
        try:
            render_strip(bag, out, robot=run.robot, scene=run.scene or None, arm=run.arm)
        except (RenderUnavailable, pb.RunError) as exc:
            log(f"  keyframes of {run.label} skipped: {exc}")
            continue
        written.append(str(out))
    return written


def _even_size(size) -> tuple[int, int]:
    width, height = (int(x) for x in size)
    if width < 16 or height < LABEL_HEIGHT + 16:
        raise ValueError(f"frame size {width}x{height}: at least 16x{LABEL_HEIGHT + 16} pixels")
    return width - width % 2, height - height % 2  # H.264 4:2:0 wants even sizes


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size {text!r}: expected WxH, e.g. 640x480") from None
    return w, h


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="dvrk-render",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("bag", help="recorded run (.mcap, or a rosbag2 folder)")
    parser.add_argument("-o", "--out", help="MP4 to write (default: BAG with .mp4)")
    parser.add_argument("--strip", help="also write the keyframe strip PNG here")
    parser.add_argument("--size", type=_size, default=(640, 480), help="WxH (default 640x480)")
    parser.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    parser.add_argument("--robot", help="robot name or ADF file (default: what the bag names)")
    parser.add_argument("--scene", help="scene YAML (default: what the bag names)")
    parser.add_argument("--arm", help="arm namespace (default: the bag's only one)")
    parser.add_argument("--foxglove", help="also write a copy of the bag with /tf, "
                        "/robot_description and scene markers for Foxglove")  # fmt: skip
    args = parser.parse_args(argv)
    if not args.fps > 0:
        parser.error(f"--fps must be > 0, got {args.fps}")
    try:
        run = pb.open_run(args.bag, robot=args.robot, scene=args.scene, arm=args.arm)
        if args.foxglove:
            from dvrk_impedance.viz.foxglove import convert

            print(f"foxglove bag: {convert(run, args.foxglove)}")
        out = Path(args.out or Path(args.bag).with_suffix(".mp4"))
        stats = render_video(None, out, size=args.size, fps=args.fps, run=run)
        print(
            f"video: {out} ({stats['frames']} frames {stats['width']}x{stats['height']} at "
            f"{stats['fps']:g} fps, {stats['ms_per_frame']:.1f} ms/frame)"
        )
        if args.strip:
            print(f"keyframes: {render_strip(None, args.strip, run=run)}")
    except RenderUnavailable as exc:
        print(f"dvrk-render: {exc}", file=sys.stderr)
        return EXIT_NO_GL
    except (pb.RunError, ValueError, OSError) as exc:
        print(f"dvrk-render: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return 0


if __name__ == "__main__":
    sys.exit(main())
