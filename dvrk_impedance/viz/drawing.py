"""One run drawn by MuJoCo offscreen: camera, floor, markers and the time on each frame.

EGL by default (Mesa's software renderer where there is no GPU); `check_gl` says what to
install where no context can be made. The markers are user geoms added to the MjvScene after
each update: the target trajectory (`setpoint_cp`) green, the tip's path blue, the applied
push red and the contact force orange, both from the tip where they act.
"""

from __future__ import annotations

import os
import threading

import mujoco
import numpy as np

from dvrk_impedance.viz import playback as pb

__all__ = ["RenderUnavailable", "check_gl", "Drawing", "LABEL_HEIGHT", "COLORS"]

TRAIL_SEGMENTS = 80  # line segments drawn for a whole path (subsampled)
LABEL_HEIGHT = 26  # [px] band at the top of each frame holding the time
FRAME_MARGIN = 1.12  # camera distance over the closest that keeps everything in view
AZIMUTH_OFF_AXIS = 35.0  # [deg] of the default view from square on to the widest extent
COLORS = {
    "target": (0.1, 0.7, 0.2, 1.0),
    "tip": (0.15, 0.35, 0.9, 1.0),
    "push": (0.9, 0.1, 0.1, 1.0),
    "contact": (1.0, 0.55, 0.0, 1.0),
}


class RenderUnavailable(RuntimeError):
    """No offscreen GL context here; the message says what to install."""


class _KeptGLContext:
    """A GL context class as `mujoco.Renderer` calls it, giving every renderer of a thread
    one context that none of them frees: with Mesa's software GL the first MuJoCo render
    context made in a GL context costs 80-100 ms (its shaders compiled), each further one
    4-9 ms, and every keyframe strip makes a renderer (27 in `dvrk-run --all`)."""

    def __init__(self, cls):
        self.cls, self._local = cls, threading.local()

    def __call__(self, width: int, height: int) -> _KeptGLContext:
        if getattr(self._local, "context", None) is None:
            self._local.context = self.cls(width, height)
        return self

    def make_current(self) -> None:
        self._local.context.make_current()

    def as_current(self):
        return self._local.context.as_current()

    def free(self) -> None:
        """Kept for the thread's next renderer (freed with the process)."""


def _use_egl_unless_chosen() -> None:
    """Headless by default: without a display only EGL (or OSMesa) gives a GL context. Set
    here, not through MUJOCO_GL before `import mujoco`: where EGL is missing that import
    itself would fail, and with it everything that simulates. Either way the context is
    kept for the next renderer (`_KeptGLContext`)."""
    from mujoco.rendering.classic import gl_context

    current = gl_context.GLContext
    kept = isinstance(current, _KeptGLContext)
    chosen = current.cls if kept else current  # MUJOCO_GL's class (the user's choice), or none
    if not os.environ.get("MUJOCO_GL"):
        try:
            from mujoco.egl import GLContext as chosen
        except Exception as exc:  # noqa: BLE001 - PyOpenGL fails in several ways without libEGL
            raise RenderUnavailable(_missing_gl(exc)) from None
    if chosen is not None and not (kept and current.cls is chosen):
        gl_context.GLContext = _KeptGLContext(chosen)


def check_gl() -> None:
    """Raise RenderUnavailable (saying what to install) unless an offscreen GL context works."""
    _use_egl_unless_chosen()
    try:
        with mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 16, 16):
            pass
    except Exception as exc:  # noqa: BLE001 - every back end fails its own way
        raise RenderUnavailable(_missing_gl(exc)) from None


def _missing_gl(exc: Exception) -> str:
    return (
        f"offscreen rendering unavailable (MUJOCO_GL={os.environ.get('MUJOCO_GL') or 'egl'}: "
        f"{exc}); "
        "on Debian install Mesa's EGL: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri "
        "libgles2 (./dev does it)"
    )


class Drawing:
    """Frames of one run at a fixed size. `frame(t, label)` -> (H, W, 3) uint8 RGB.

    width, height: pixels; azimuth, elevation: camera angles [deg] (default: looking across
    the widest horizontal extent of what moves, from above); antialias: 4x multisampling
    (with Mesa's software GL it costs several times the frame: for stills)."""

    def __init__(
        self, run: pb.Run, *, width=640, height=480, azimuth=None, elevation=-40.0,
        antialias: bool = False,
    ):  # fmt: skip
        self.run = run
        self.playback = play = pb.Playback(run)
        points = self._extent_points()
        lo, hi = points.min(0), points.max(0)
        extent = float(np.linalg.norm(hi - lo))
        self.force_scale = self._force_scale(extent)
        points = np.concatenate([points, *self._arrow_tails(points)])
        pb.add_floor(play.spec, lo[2] - pb.FLOOR_MARGIN, 10.0 * extent + 2.0, extent / 8.0)
        play.spec.worldbody.add_light(
            pos=[(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2] + 2.0 * extent],
            dir=[0.0, 0.0, -1.0],
            castshadow=True,
            diffuse=[0.5, 0.5, 0.5],
        )
        self.playback = play = pb.Playback(run, play.spec)  # recompiled with floor and light
        play.model.vis.global_.offwidth = max(width, play.model.vis.global_.offwidth)
        play.model.vis.global_.offheight = max(height, play.model.vis.global_.offheight)
        play.model.vis.quality.offsamples = 4 if antialias else 0
        _use_egl_unless_chosen()
        try:
            # The time's band sits above the picture, not over it.
            self.renderer = mujoco.Renderer(play.model, height - LABEL_HEIGHT, width, max_geom=4000)
        except Exception as exc:  # noqa: BLE001 - every back end fails its own way
            raise RenderUnavailable(_missing_gl(exc)) from None
        self.camera = self._camera(points, azimuth, elevation, width / (height - LABEL_HEIGHT))
        self.width, self.height = width, height
        self._paths = {
            "target": self._path(run.setpoint),
            "tip": self._path(run.tip),
        }
        self._font = _font(16)

    # --- set-up -------------------------------------------------------------------------

    def _extent_points(self) -> np.ndarray:
        """(P, 3) world-frame corners of every drawn geom's box at 24 instants of the run,
        and the recorded paths: what the camera must keep in view."""
        play, m = self.playback, self.playback.model
        drawn = np.flatnonzero(m.geom_group < pb.HIDDEN_GROUP)
        center, half = m.geom_aabb[drawn, :3], m.geom_aabb[drawn, 3:]
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        points = [play.to_world(s[1]) for s in (self.run.setpoint, self.run.tip) if s is not None]
        for t in np.linspace(self.run.start, self.run.end, 24):
            play.pose(t)
            R = play.data.geom_xmat[drawn].reshape(-1, 3, 3)
            local = center[:, None, :] + signs[None] * half[:, None, :]  # (G, 8, 3)
            points.append(
                (np.einsum("gij,gkj->gki", R, local) + play.data.geom_xpos[drawn, None]).reshape(
                    -1, 3
                )
            )
        return np.concatenate(points)

    def _force_scale(self, extent: float) -> float:
        """[m/N] a typical force (not an impact's spike) is drawn a sixth of the scene long."""
        run = self.run
        magnitudes = np.concatenate(
            [np.linalg.norm(f[1], axis=1) for f in (run.applied, run.contact) if f is not None]
            + [np.zeros(1)]
        )
        typical = np.percentile(magnitudes[magnitudes > 0], 90) if magnitudes.any() else 0.0
        return extent / 6.0 / typical if typical > 0 else 0.0

    def _arrow_tails(self, points) -> list[np.ndarray]:
        """Where the push arrows end (they start at the tip), to keep them in view too."""
        run, play = self.run, self.playback
        if run.applied is None or run.tip is None or not self.force_scale:
            return []
        t, f = run.applied
        on = np.flatnonzero(np.linalg.norm(f, axis=1) > 0)
        k = np.clip(np.searchsorted(run.tip[0], t[on]), 0, len(run.tip[0]) - 1)
        return [play.to_world(run.tip[1][k] + f[on] * self.force_scale)]

    def _camera(self, points, azimuth, elevation, aspect) -> mujoco.MjvCamera:
        """Free camera at the given angles, centred on the points and as close as it can be
        with all of them in view."""
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        lo, hi = points.min(0), points.max(0)
        size = hi - lo
        if azimuth is None:  # three-quarter view across the widest horizontal extent
            azimuth = 90.0 + AZIMUTH_OFF_AXIS if size[0] >= size[1] else AZIMUTH_OFF_AXIS
        cam.azimuth, cam.elevation = float(azimuth), float(elevation)
        az, el = np.radians(cam.azimuth), np.radians(cam.elevation)
        forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        center = (lo + hi) / 2.0
        x, y = (points - center) @ right, (points - center) @ up
        center = center + right * (x.max() + x.min()) / 2.0 + up * (y.max() + y.min()) / 2.0
        v = points - center
        tan_y = np.tan(np.radians(self.playback.model.vis.global_.fovy) / 2.0)
        need = np.maximum(np.abs(v @ up) / tan_y, np.abs(v @ right) / (tan_y * aspect))
        cam.lookat[:] = center
        cam.distance = FRAME_MARGIN * float(np.max(need - v @ forward))
        return cam

    def _path(self, series):
        if series is None or not len(series[0]):
            return None
        t, p = series
        keep = np.unique(np.linspace(0, len(t) - 1, TRAIL_SEGMENTS + 1).astype(int))
        return t[keep], self.playback.to_world(p[keep])

    # --- markers ------------------------------------------------------------------------

    def _geom(self, kind, a, b, width, rgba) -> None:
        scn = self.renderer.scene
        if scn.ngeom >= scn.maxgeom:
            return
        g = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(g, kind, np.zeros(3), np.zeros(3), np.zeros(9), np.array(rgba))
        mujoco.mjv_connector(g, kind, width, np.asarray(a, float), np.asarray(b, float))
        g.category = mujoco.mjtCatBit.mjCAT_DECOR
        scn.ngeom += 1

    def _polyline(self, points, width, rgba) -> None:
        for a, b in zip(points[:-1], points[1:], strict=True):
            self._geom(mujoco.mjtGeom.mjGEOM_LINE, a, b, width, rgba)

    def _sphere(self, p, radius, rgba) -> None:
        scn = self.renderer.scene
        if scn.ngeom < scn.maxgeom:
            size = np.array([radius, radius, radius])
            mujoco.mjv_initGeom(
                scn.geoms[scn.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, size,
                np.asarray(p, float), np.eye(3).ravel(), np.array(rgba),
            )  # fmt: skip
            scn.ngeom += 1

    def _force(self, series, t, tip, rgba) -> float:
        """Arrow of the force at t from the tip, where it acts (nothing if none); returns
        its magnitude [N]."""
        if series is None or not self.force_scale:
            return 0.0
        ts, f = series
        k = int(np.searchsorted(ts, t, side="right")) - 1
        if k < 0 or not np.any(f[k]):
            return 0.0
        vec = (f[k] @ self.playback.R_wb.T) * self.force_scale
        start, end = tip, tip + vec
        # MuJoCo 4.0 (pinned) draws an mjGEOM_ARROW half as long as its size[2], which
        # mjv_connector sets to the distance: aim twice as far to end where we mean.
        self._geom(mujoco.mjtGeom.mjGEOM_ARROW, start, 2.0 * end - start, 0.006, rgba)
        return float(np.linalg.norm(f[k]))

    def _markers(self, t: float) -> list[str]:
        notes = []
        target = self._paths["target"]
        if target is not None:
            self._polyline(target[1], 2.0, COLORS["target"])
            k = max(int(np.searchsorted(target[0], t, side="right")) - 1, 0)
            self._sphere(target[1][k], 0.006, COLORS["target"])
        tip_path = self._paths["tip"]
        if tip_path is not None:
            k = int(np.searchsorted(tip_path[0], t, side="right"))
            if k > 1:
                self._polyline(tip_path[1][:k], 3.0, COLORS["tip"])
        m, d = self.playback.model, self.playback.data
        tip = d.site_xpos[m.site(pb.EE_SITE).id].copy()
        push = self._force(self.run.applied, t, tip, COLORS["push"])
        if push:
            notes.append(f"push {push:.2f} N")
        contact = self._force(self.run.contact, t, tip, COLORS["contact"])
        if contact >= 0.05:
            notes.append(f"contact {contact:.2f} N")
        return notes

    # --- frames -------------------------------------------------------------------------

    def frame(self, t: float, label: str = "") -> np.ndarray:
        """(H, W, 3) uint8 image of the run at time t [s], the time (and label) written on it."""
        self.playback.pose(t)
        self.renderer.update_scene(self.playback.data, self.camera)
        notes = self._markers(t)
        image = self.renderer.render()
        text = "   ".join([f"t = {t - self.run.start:6.2f} s", *([label] if label else []), *notes])
        return _label(image, text, self._font)

    def close(self) -> None:
        self.renderer.close()


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow without FreeType: the fixed bitmap font
        return ImageFont.load_default()


def _label(image: np.ndarray, text: str, font) -> np.ndarray:
    """The image with a white band of LABEL_HEIGHT above it holding `text`."""
    from PIL import Image, ImageDraw

    band = Image.new("RGB", (image.shape[1], LABEL_HEIGHT), (255, 255, 255))
    ImageDraw.Draw(band).text((8, 4), text, fill=(20, 20, 20), font=font)
    return np.concatenate((np.asarray(band), image), axis=0)
