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

import numpy as np
import pinocchio as pin

from dvrk_impedance.bags import BagWriter
from dvrk_impedance.bags.cdr import serialize
from dvrk_impedance.control.core import Controller
from dvrk_impedance.model.robot import load

JOINT_STATE = "sensor_msgs/msg/JointState"
POSE = "geometry_msgs/msg/PoseStamped"
TWIST = "geometry_msgs/msg/TwistStamped"
WRENCH = "geometry_msgs/msg/WrenchStamped"


def _header(frame_id: str) -> SimpleNamespace:
    return SimpleNamespace(stamp=SimpleNamespace(sec=0, nanosec=0), frame_id=frame_id)


def _vector() -> SimpleNamespace:
    return SimpleNamespace(x=0.0, y=0.0, z=0.0)


class _Messages:
    """Message shells the CDR writer reads (attribute for attribute the ROS types'), filled in
    place each period as the nodes fill theirs."""

    def __init__(self, frame_id: str, names: list[str]):
        self.js = SimpleNamespace(header=_header(frame_id), name=names)
        self.jf = SimpleNamespace(header=_header(frame_id), name=names, position=[], velocity=[])
        self.cp = SimpleNamespace(header=_header(frame_id), pose=self.pose())
        self.setpoint = SimpleNamespace(header=_header(frame_id), pose=self.pose())
        self.cv = SimpleNamespace(
            header=_header(frame_id), twist=SimpleNamespace(linear=_vector(), angular=_vector())
        )
        self.cf = SimpleNamespace(
            header=_header(frame_id), wrench=SimpleNamespace(force=_vector(), torque=_vector())
        )
        self.push = SimpleNamespace(
            header=_header(frame_id), wrench=SimpleNamespace(force=_vector(), torque=_vector())
        )

    @staticmethod
    def pose() -> SimpleNamespace:
        return SimpleNamespace(
            position=_vector(), orientation=SimpleNamespace(x=0.0, y=0.0, z=0.0, w=1.0)
        )


def _stamp(msg, t_ns: int) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)


def _fill_xyz(v, values) -> None:
    v.x, v.y, v.z = values


def _fill_wrench(wrench, w) -> None:
    _fill_xyz(wrench.force, w[:3].tolist())
    _fill_xyz(wrench.torque, w[3:].tolist())


def run_inprocess(run, bag_path: Path, *, typed=None) -> dict:
    """Run one scenario `Run` (see experiments.scenarios) and record it to `bag_path`;
    returns the message counts per topic. `typed(name, value)` converts a `set` event's values
    as the parameter service would (the runner's)."""
    from sim_bridge.sim_node import _quaternion, load_scene
    from sim_bridge.world import World

    robot = load(run.robot)
    arm = run.arm
    world = World(
        robot,
        scene=load_scene(run.scene),
        initial_joint_positions=run.initial_joint_positions or None,
    )
    controller = Controller(robot, dict(run.controller))
    frame = f"{arm}_base"
    msgs = _Messages(frame, list(world.joint_names))
    quat = np.zeros(4)
    ns = f"/{arm}"
    topics = {
        "js": (f"{ns}/measured_js", JOINT_STATE),
        "cp": (f"{ns}/measured_cp", POSE),
        "cv": (f"{ns}/measured_cv", TWIST),
        "cf": (f"{ns}/spatial/measured_cf", WRENCH),
        "jf": (f"{ns}/servo_jf", JOINT_STATE),
        "push": (f"{ns}/sim/applied_wrench", WRENCH),
        "setpoint": (f"{ns}/setpoint_cp", POSE),
    }
    objects = {name: f"/sim/{name}/measured_cp" for name in world.objects}
    object_msgs = {
        name: SimpleNamespace(header=_header(frame), pose=msgs.pose()) for name in objects
    }
    pushes = sorted(
        (round(float(e["at"]) * 1e9), np.array((list(e["push"]) + [0.0] * 6)[:6], dtype=float))
        for e in run.events
        if "push" in e
    )
    pushes = [(at, world.check_wrench(w)) for at, w in pushes]
    gains = [e for e in run.events if "set" in e]
    end_ns = round(run.duration * 1e9)

    def fill_pose(pose, T):
        _fill_xyz(pose.position, T[:3, 3].tolist())
        o = pose.orientation
        o.w, o.x, o.y, o.z = _quaternion(T[:3, :3], quat).tolist()

    with BagWriter(bag_path) as bag:
        for topic, msg_type in topics.values():
            bag.add_topic(topic, msg_type)
        for topic in objects.values():
            bag.add_topic(topic, POSE)

        def write(key_or_topic, msg, t_ns, msg_type=None):
            topic, kind = topics.get(key_or_topic, (key_or_topic, msg_type))
            bag.write(topic, serialize(msg, kind), t_ns)

        last_ns = None
        while True:
            t_ns = world.time_ns
            # The simulator's state, in its publishing order (measured_js last).
            T = world.measured_cp()
            for msg in (msgs.cp, msgs.cv, msgs.cf, msgs.js):
                _stamp(msg, t_ns)
            fill_pose(msgs.cp.pose, T)
            write("cp", msgs.cp, t_ns)
            twist = world.measured_cv().tolist()
            _fill_xyz(msgs.cv.twist.linear, twist[:3])
            _fill_xyz(msgs.cv.twist.angular, twist[3:])
            write("cv", msgs.cv, t_ns)
            _fill_wrench(msgs.cf.wrench, world.measured_cf())
            write("cf", msgs.cf, t_ns)
            for name, T_obj in world.object_poses().items():
                _stamp(object_msgs[name], t_ns)
                fill_pose(object_msgs[name].pose, T_obj)
                write(objects[name], object_msgs[name], t_ns, POSE)
            q, v, effort = world.measured_js()
            msgs.js.position, msgs.js.velocity, msgs.js.effort = q, v, effort
            write("js", msgs.js, t_ns)
            if t_ns >= end_ns:
                break
            # The controller node's answer.
            while gains and t_ns >= round(float(gains[0]["at"]) * 1e9):
                event = gains.pop(0)
                controller.configure(
                    {k: typed(k, x) if typed else x for k, x in event["set"].items()}
                )
            dt = controller.dt
            if last_ns is not None and t_ns > last_ns:
                dt = (t_ns - last_ns) * 1e-9
            last_ns = t_ns
            tau = controller.update(t_ns * 1e-9, q.copy(), v.copy(), dt=min(dt, 0.1))
            msgs.jf.header.stamp = msgs.js.header.stamp
            msgs.jf.effort = tau
            write("jf", msgs.jf, t_ns)
            _stamp(msgs.setpoint, t_ns)
            x, y, z, w = pin.Quaternion(controller.target.oMd[:3, :3]).coeffs()
            _fill_xyz(msgs.setpoint.pose.position, controller.target.oMd[:3, 3].tolist())
            o = msgs.setpoint.pose.orientation
            o.x, o.y, o.z, o.w = float(x), float(y), float(z), float(w)
            write("setpoint", msgs.setpoint, t_ns)
            # The simulator's step: clamp, due pushes, one control period.
            command, _ = world.check_effort(world.by_name(msgs.jf.name, tau))
            while pushes and pushes[0][0] <= t_ns:
                at, wrench = pushes.pop(0)
                world.set_applied_wrench(wrench)
                _stamp(msgs.push, at)
                _fill_wrench(msgs.push.wrench, wrench)
                write("push", msgs.push, t_ns)
            world.set_effort(command)
            if not world.step():
                raise RuntimeError(f"run {run.label}: {world.instability}")
        return dict(bag.message_counts)
