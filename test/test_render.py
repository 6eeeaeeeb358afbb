"""dvrk-render: a bag made by stepping a World in-process, drawn headless to MP4 and PNG."""

from __future__ import annotations

from types import SimpleNamespace as Msg

import av
import numpy as np
import pytest
from world_bags import joint_state, record

from dvrk_impedance.bags import BagWriter, cdr, read_bag
from dvrk_impedance.model.robot import load
from dvrk_impedance.viz import playback, render
from dvrk_impedance.viz.events import keyframes

MOVE_UNTIL, DURATION, FPS = 0.6, 1.8, 10.0
SIZE = (160, 120)


@pytest.fixture(scope="module")
def mtm():
    return load("mtm")


@pytest.fixture(scope="module")
def gl():
    """Skip (saying why) where no offscreen GL context can be made."""
    try:
        render.check_gl()
    except render.RenderUnavailable as exc:
        pytest.skip(str(exc))


@pytest.fixture(scope="module")
def moving_bag(tmp_path_factory, mtm):
    """MTM swinging until MOVE_UNTIL, then held (the PD settles well before 1.2 s)."""
    path = tmp_path_factory.mktemp("render") / "moving.mcap"
    record(path, mtm, arm="MTMR", duration=DURATION, move_until=MOVE_UNTIL, js_every=10)
    return path


def _decode(path):
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        codec = stream.codec_context.name
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    return codec, frames


def test_video_has_every_frame_and_moves_only_where_the_arm_moved(gl, moving_bag, tmp_path):
    out = tmp_path / "run.mp4"
    stats = render.render_video(moving_bag, out, size=SIZE, fps=FPS, progress=False)
    codec, frames = _decode(out)
    n = round(DURATION * FPS) + 1  # both ends
    assert codec == "h264" and stats["frames"] == n and len(frames) == n
    assert all(f.shape == (SIZE[1], SIZE[0], 3) for f in frames)
    # Below the time label; H.264 is lossy, so "same" is a small mean difference.
    body = [f[render.LABEL_HEIGHT + 2 :].astype(float) for f in frames]
    change = [np.abs(b - a).mean() for a, b in zip(body[:-1], body[1:], strict=True)]
    q = read_bag(moving_bag).topic("/MTMR/measured_js").position
    moving = [change[k] for k in range(1, round(MOVE_UNTIL * FPS) - 1)]
    still = [change[k] for k in range(round(1.2 * FPS), n - 1)]
    assert np.ptp(q[: round(MOVE_UNTIL * 100)], axis=0).max() > 0.25  # it did swing
    assert np.abs(q[120:] - q[-1]).max() < 1e-3  # and held still from 1.2 s
    assert min(moving) > 1.0, moving
    assert max(still) < 0.2, still
    # The time label is drawn: the band changes with the time even where the arm holds.
    assert np.abs(frames[-1][: render.LABEL_HEIGHT] - frames[-2][: render.LABEL_HEIGHT]).max()


def _header(t_ns):
    stamp = Msg(sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    return Msg(stamp=stamp, frame_id="MTMR_base")


def _pose_cdr(p, t_ns) -> bytes:
    pose = Msg(position=Msg(x=p[0], y=p[1], z=p[2]), orientation=Msg(x=0.0, y=0.0, z=0.0, w=1.0))
    return cdr.serialize(Msg(header=_header(t_ns), pose=pose), "geometry_msgs/msg/PoseStamped")


def _wrench_cdr(f, t_ns) -> bytes:
    wrench = Msg(force=Msg(x=f[0], y=f[1], z=f[2]), torque=Msg(x=0.0, y=0.0, z=0.0))
    msg = Msg(header=_header(t_ns), wrench=wrench)
    return cdr.serialize(msg, "geometry_msgs/msg/WrenchStamped")


PUSH_TOPICS = {
    "/MTMR/measured_js": "sensor_msgs/msg/JointState",
    "/MTMR/measured_cp": "geometry_msgs/msg/PoseStamped",
    "/MTMR/setpoint_cp": "geometry_msgs/msg/PoseStamped",
    "/MTMR/sim/applied_wrench": "geometry_msgs/msg/WrenchStamped",
}


def _push_bag(path, mtm, t_on=0.4, t_off=0.6, force=(0.0, 3.0, 0.0)):
    """World held by a joint PD, pushed at the tip between t_on and t_off, recorded like the
    simulator does: the applied wrench when applied, measured_js/measured_cp at 100 Hz, and
    a fixed setpoint_cp (the tip at rest)."""
    from sim_bridge.world import World

    world = World(mtm)
    home = world.initial_joint_positions.copy()
    target = world.measured_cp()[:3, 3].copy()
    kp = 20.0 * mtm.effort_limits / mtm.effort_limits.max()
    pushes = {round(t_on * 1000): force, round(t_off * 1000): (0.0, 0.0, 0.0)}
    with BagWriter(path, overwrite=True) as bag:
        for topic, kind in PUSH_TOPICS.items():
            bag.add_topic(topic, kind)
        for k in range(1001):
            t_ns = world.time_ns
            if k in pushes:
                world.set_applied_wrench([*pushes[k], 0.0, 0.0, 0.0])
                bag.write("/MTMR/sim/applied_wrench", _wrench_cdr(pushes[k], t_ns), t_ns)
            q, v, e = world.measured_js()
            if k % 10 == 0:
                js = joint_state(world.joint_names, q, v, e, t_ns, "MTMR_base")
                bag.write("/MTMR/measured_js", js, t_ns)
                bag.write("/MTMR/measured_cp", _pose_cdr(world.measured_cp()[:3, 3], t_ns), t_ns)
                bag.write("/MTMR/setpoint_cp", _pose_cdr(target, t_ns), t_ns)
            world.set_effort(mtm.gravity(q) + kp * (home - q) - 0.5 * v)
            world.step()
    return path


def test_drawings_in_turn_and_in_another_thread_draw_the_same(gl, moving_bag):
    """Every renderer of a thread draws on one GL context that none of them frees (with Mesa's
    software GL a new context cost each drawing 80-100 ms of shader compiling): a drawing made
    after another was closed draws on, and so does one in a second thread while the first
    thread's drawing is open (its own context: EGL makes one current in one thread only)."""
    import threading

    run = playback.open_run(moving_bag)

    def draw() -> np.ndarray:
        drawing = render.Drawing(run, width=SIZE[0], height=SIZE[1])
        try:
            return drawing.frame(run.start + MOVE_UNTIL / 2)
        finally:
            drawing.close()

    first = draw()
    open_here = render.Drawing(run, width=SIZE[0], height=SIZE[1])
    try:
        open_here.frame(run.start)
        elsewhere = []
        thread = threading.Thread(target=lambda: elsewhere.append(draw()))
        thread.start()
        thread.join()
        assert len(elsewhere) == 1, "the drawing in another thread failed"
    finally:
        open_here.close()
    assert np.array_equal(draw(), first) and np.array_equal(elsewhere[0], first)
    assert first[render.LABEL_HEIGHT :].std() > 5.0  # a picture, not a blank frame


def test_keyframes_are_the_run_s_events(mtm, tmp_path):
    run = playback.open_run(_push_bag(tmp_path / "push.mcap", mtm))
    frames = keyframes(run, 6)
    times = [t for t, _ in frames]
    at = {label.split(" ")[0] if label.startswith("max") else label: t for t, label in frames}
    assert len(frames) == 6 and times == sorted(times)
    assert times[0] == run.start and times[-1] == run.end
    assert at["push starts"] == pytest.approx(0.4) and at["push ends"] == pytest.approx(0.6)
    assert at["max"] > 0.6
    # max deflection: the tip's largest distance from the target, checked from the bag.
    tip = read_bag(run.path).topic("/MTMR/measured_cp")
    k = int(np.argmax(np.linalg.norm(tip.position - run.setpoint[1][0], axis=1)))
    assert at["max"] == pytest.approx(tip.t[k])


def test_strip_is_six_labelled_frames(gl, mtm, tmp_path):
    from PIL import Image

    bag = _push_bag(tmp_path / "push.mcap", mtm)
    out = render.render_strip(bag, tmp_path / "strip.png", size=(200, 150))
    image = np.asarray(Image.open(out).convert("RGB"))
    assert image.shape == (150, 6 * 200, 3)
    tiles = [image[render.LABEL_HEIGHT + 2 :, k * 200 : (k + 1) * 200] for k in range(6)]
    # The push frame shows a red arrow; the start frame (no push yet) none.
    red = [((t[..., 0] > 180) & (t[..., 1] < 80) & (t[..., 2] < 80)).sum() for t in tiles]
    k_push = [t for t, _ in keyframes(playback.open_run(bag))].index(pytest.approx(0.4))
    assert red[0] == 0 and red[k_push] > 8, red


def test_robot_is_found_from_the_joint_names_or_the_metadata(mtm, moving_bag, tmp_path):
    assert playback.open_run(moving_bag).robot.joint_names == mtm.joint_names
    odd = tmp_path / "odd.mcap"
    with BagWriter(odd) as bag:
        bag.add_topic("/ARM/measured_js", "sensor_msgs/msg/JointState")
        bag.write("/ARM/measured_js", joint_state(["a", "b"], [0.0, 1.0], [], [], 0, ""), 0)
    with pytest.raises(playback.RunError, match="pass --robot"):
        playback.open_run(odd)
    kuka = load("kuka")
    named = tmp_path / "named.mcap"
    with BagWriter(named) as bag:
        bag.add_metadata(playback.METADATA, {"robot": "mtm"})
        bag.add_topic("/ARM/measured_js", "sensor_msgs/msg/JointState")
        q = list(kuka.home)
        bag.write("/ARM/measured_js", joint_state(kuka.joint_names, q, [], [], 0, ""), 0)
    with pytest.raises(playback.RunError, match="robot mtm has joints"):
        playback.open_run(named)  # the metadata names the MTM: the KUKA's joints are refused


def test_cli_writes_video_and_strip_and_reports_bad_input(gl, moving_bag, tmp_path, capsys):
    out, strip = tmp_path / "cli.mp4", tmp_path / "cli.png"
    code = render.main([str(moving_bag), "-o", str(out), "--strip", str(strip),
                        "--size", "96x72", "--fps", "5"])  # fmt: skip
    assert code == 0 and out.stat().st_size > 0 and strip.stat().st_size > 0
    assert len(_decode(out)[1]) == round(DURATION * 5) + 1
    assert render.main([str(tmp_path / "missing.mcap")]) == render.EXIT_BAD_INPUT
    assert "missing.mcap" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        render.main([str(moving_bag), "--size", "big"])


def test_without_egl_rendering_is_refused_with_what_to_install(moving_bag, tmp_path, monkeypatch):
    import sys

    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setitem(sys.modules, "mujoco.egl", None)  # as if libEGL were not installed
    with pytest.raises(render.RenderUnavailable, match="apt-get install libegl1"):
        render.check_gl()
    assert render.main([str(moving_bag), "-o", str(tmp_path / "x.mp4")]) == render.EXIT_NO_GL
    assert not (tmp_path / "x.mp4").exists()
    assert playback.open_run(moving_bag).q.shape[1] == 7  # replaying needs no GL
