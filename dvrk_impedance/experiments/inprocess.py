"""The in-process engine: one scenario run with the World and the controller core stepped in
this process, as ros2_control runs a controller inside the hardware loop. No DDS.

Each control period does what the two nodes do over DDS in lockstep, in the same order and
with the same numbers: the world's state is recorded as the simulator publishes it, the
controller core answers it with the effort the controller node would send (same stamp, same
dt), the simulator's clamp, push schedule and step follow. The bag has the simulator's topics,
types and stamps, written straight to MCAP through the same CDR writer, so `dvrk-analyze`, the
scenario checks and `dvrk-render` read it as they read a DDS run's bag; positions and efforts
are bit-identical to the DDS engine's for the same run (tested).

Gain changes (`set` events) apply at the first control period at or after their time; over DDS
they apply when the parameter service answers, a period or two later.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from dvrk_impedance.bags import BagWriter
from dvrk_impedance.bags.cdr import Template
from dvrk_impedance.control.core import Controller
from dvrk_impedance.model.robot import load
from dvrk_impedance.ros.conversions import pose_values
from dvrk_impedance.topics import controller_setpoint_cp
from dvrk_impedance.viz.foxglove import TF_TOPIC, Recorder

JOINT_STATE = "sensor_msgs/msg/JointState"
POSE = "geometry_msgs/msg/PoseStamped"
TWIST = "geometry_msgs/msg/TwistStamped"
WRENCH = "geometry_msgs/msg/WrenchStamped"


def _shell(frame_id: str, msg_type: str, names=()):
    """A message shell the CDR writer reads, attribute for attribute the ROS type's."""
    v = SimpleNamespace
    header = v(stamp=v(sec=0, nanosec=0), frame_id=frame_id)
    xyz = dict(x=0.0, y=0.0, z=0.0)
    if msg_type == JOINT_STATE:
        n = len(names)
        return v(header=header, name=list(names), position=[0.0] * n, velocity=[0.0] * n,
                 effort=[0.0] * n)  # fmt: skip
    if msg_type == POSE:
        return v(header=header, pose=v(position=v(**xyz), orientation=v(**xyz, w=1.0)))
    if msg_type == TWIST:
        return v(header=header, twist=v(linear=v(**xyz), angular=v(**xyz)))
    return v(header=header, wrench=v(force=v(**xyz), torque=v(**xyz)))


def run_inprocess(run, bag_path: Path, *, typed=None) -> dict:
    """Run one scenario `Run` (see experiments.scenarios) and record it to `bag_path`;
    returns the message counts per topic. `typed(name, value)` converts a `set` event's values
    as the parameter service would (the runner's)."""
    from sim_bridge.world import World, load_scene

    robot = load(run.robot)
    world = World(
        robot,
        scene=load_scene(run.scene),
        initial_joint_positions=run.initial_joint_positions or None,
    )
    controller = Controller(robot, dict(run.controller))
    frame, ns = f"{run.arm}_base", f"/{run.arm}"
    names = list(world.joint_names)
    topics = {  # topic -> (type, template), in the simulator's publishing order
        f"{ns}/measured_cp": POSE,
        f"{ns}/measured_cv": TWIST,
        f"{ns}/spatial/measured_cf": WRENCH,
        **{f"/sim/{name}/measured_cp": POSE for name in world.objects},
        f"{ns}/measured_js": JOINT_STATE,
        f"{ns}/servo_jf": JOINT_STATE,
        controller_setpoint_cp(run.arm): POSE,
        f"{ns}/sim/applied_wrench": WRENCH,
    }
    template = {
        topic: Template(_shell(frame, kind, names), kind)
        for topic, kind in topics.items()
        if topic != f"{ns}/servo_jf"
    }
    # servo_jf carries efforts only (empty position and velocity), as the controller sends it.
    jf = _shell(frame, JOINT_STATE, names)
    jf.position = jf.velocity = []
    template[f"{ns}/servo_jf"] = Template(jf, JOINT_STATE)
    objects = [f"/sim/{name}/measured_cp" for name in world.objects]
    pushes = sorted(
        (round(float(e["at"]) * 1e9), (list(e["push"]) + [0.0] * 6)[:6])
        for e in run.events
        if "push" in e
    )
    pushes = [(at, world.check_wrench(w)) for at, w in pushes]
    gains = [e for e in run.events if "set" in e]
    end_ns = round(run.duration * 1e9)
    # Chunks compress on a second thread while the next periods run (same bytes).
    with BagWriter(bag_path, background=True) as bag:
        for topic, kind in topics.items():
            bag.add_topic(topic, kind)
        frames = Recorder(bag, world, base_frame=frame)
        bag.add_metadata("dvrk_impedance", {"robot": run.robot, "scene": run.scene, "arm": run.arm})

        def configure(t_ns):
            while gains and t_ns >= round(float(gains[0]["at"]) * 1e9):
                changes = gains.pop(0)["set"]
                controller.configure({k: typed(k, x) if typed else x for k, x in changes.items()})

        if controller.engine == "compiled":
            compiled = _compiled_run(bag, world, controller, topics, template, pushes, run)
            _run_compiled(compiled, bag, world, controller, frames, gains, configure, run)
            return dict(bag.message_counts)

        def write(topic, t_ns, *runs, stamp_ns=None):
            data = template[topic].fill(t_ns if stamp_ns is None else stamp_ns, *runs)
            bag.write(topic, data, t_ns)

        last_ns = None
        while True:
            t_ns = world.time_ns
            # The simulator's state, in its publishing order (measured_js last).
            oMtip = world.measured_cp()
            write(f"{ns}/measured_cp", t_ns, pose_values(oMtip))
            write(f"{ns}/measured_cv", t_ns, world.measured_cv())
            write(f"{ns}/spatial/measured_cf", t_ns, world.measured_cf())
            for topic, T_obj in zip(objects, world.object_poses().values(), strict=True):
                write(topic, t_ns, pose_values(T_obj))
            q, v, effort = world.measured_js()
            q, v = q.copy(), v.copy()
            write(f"{ns}/measured_js", t_ns, q, v, effort)
            frames.record(t_ns)
            if t_ns >= end_ns:
                break
            # The controller node's answer, stamped like the state it answers.
            configure(t_ns)
            dt = controller.dt
            if last_ns is not None and t_ns > last_ns:
                dt = (t_ns - last_ns) * 1e-9
            last_ns = t_ns
            tau = controller.update(t_ns * 1e-9, q, v, dt=min(dt, 0.1))
            write(f"{ns}/servo_jf", t_ns, tau)
            write(controller_setpoint_cp(run.arm), t_ns, pose_values(controller.target.oMd))
            # The simulator's step: clamp, due pushes, one control period.
            command, _ = world.check_effort(world.by_name(names, tau))
            while pushes and pushes[0][0] <= t_ns:
                at, wrench = pushes.pop(0)
                world.set_applied_wrench(wrench)
                write(f"{ns}/sim/applied_wrench", t_ns, wrench, stamp_ns=at)
            world.set_effort(command)
            if not world.step():
                raise RuntimeError(f"run {run.label}: {world.instability}")
        return dict(bag.message_counts)


def compiled_template(bag, topic: str, template: Template):
    """The compiled core's `MessageTemplate` of a topic's CDR template, on its bag channel."""
    from dvrk_impedance.model.robot_terms import _compiled

    t = template
    return _compiled.message_template(
        t.layout, t.stamp_offset, t.run_offsets, bag.channel_id(topic), 0
    )


def _compiled_run(bag, world, controller, topics, template, pushes, run):
    """The compiled core's `Run`: the same templates, channels, pushes and waypoints."""
    from dvrk_impedance.model.robot_terms import _compiled

    def message(topic):
        return compiled_template(bag, topic, template[topic])

    ns = f"/{run.arm}"
    compiled = _compiled.Run()
    state = (f"{ns}/measured_cp", f"{ns}/measured_cv", f"{ns}/spatial/measured_cf")
    answer = (f"{ns}/measured_js", f"{ns}/servo_jf", controller_setpoint_cp(run.arm),
              f"{ns}/sim/applied_wrench")  # fmt: skip
    compiled.set_topics(
        *map(message, state),
        [message(f"/sim/{name}/measured_cp") for name in world.objects],
        *map(message, answer),
    )
    for at, wrench in pushes:
        compiled.add_push(at, wrench)
    w = controller.waypoints  # the controller's own, from its parameters
    if w is not None:
        compiled.set_waypoints(list(w.offsets), w.band, w.delay, w.left)
    compiled.end_ns = round(run.duration * 1e9)
    compiled.nominal_dt = controller.dt
    return compiled


def _run_compiled(compiled, bag, world, controller, frames, gains, configure, run) -> None:
    """Periods in the compiled core (GIL released), paused where Python has work: the frames
    (/tf) when due and the `set` events; the records go to the bag after each call."""
    from dvrk_impedance.model.robot_terms import _compiled

    layout = _compiled.world_layout(*world.compiled_layout())
    state = _compiled.WorldState()
    world.compiled_state(state)
    core = controller.compiled_core
    pause_ns, handed_over = 0, False
    while True:
        status = _compiled.run_periods(layout, state, core, compiled, pause_ns)
        bag.write_records(*compiled.take_records())
        world.adopt_compiled_state(state)
        if status == _compiled.RunStatus.unstable:
            world.went_unstable()
            raise RuntimeError(f"run {run.label}: {world.instability}")
        t_ns = world.time_ns
        if not handed_over:
            frames.record(t_ns)  # the description, and the frames when due
            # Without scene markers the core writes the frames itself from now on.
            handed_over = not world.scene
            if handed_over:
                compiled.set_frames(
                    *frames.frames.compiled_layout(), bag.channel_id(TF_TOPIC),
                    bag.message_counts[TF_TOPIC], frames.period_ns, frames.next_ns,
                )  # fmt: skip
        if status == _compiled.RunStatus.done:
            return
        configure(t_ns)
        # Back at least every chunk span: the records reach the file in whole chunks as
        # often as the Python writer's, so a crash in the core loses no more of the bag.
        pause_ns = t_ns + (bag.chunk_span_ns or 200_000_000)
        if not handed_over:
            pause_ns = min(pause_ns, frames.next_ns)
        if gains:
            pause_ns = min(pause_ns, round(float(gains[0]["at"]) * 1e9))
