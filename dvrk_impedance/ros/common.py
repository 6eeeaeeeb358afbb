"""Helpers shared by the package's ROS nodes: message classes by type name, SCHED_FIFO, the
environment of a simulation's processes."""

from __future__ import annotations

import contextlib
import importlib
import os
import sys
from typing import Any


def message_class(msg_type: str) -> Any:
    """'pkg/msg/Type' -> the generated Python class (ImportError / AttributeError if absent,
    ValueError if not three parts)."""
    package, kind, name = msg_type.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def simulation_environment(env=None) -> dict:
    """The environment for a simulation's processes (`env`, default os.environ, copied): DDS
    discovery on this machine only, and Fast DDS announcing every 250 ms
    (config/dds/fastdds_local.xml: why), each unless the user chose otherwise."""
    from dvrk_impedance.model.robot import config_dir  # Pinocchio: not for every node's import

    env = dict(os.environ if env is None else env)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    profile = config_dir() / "dds" / "fastdds_local.xml"
    env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(profile))
    return env


def set_fifo(
    enabled: bool, program: str, *, priority: int = 10, every_thread=False, what="--realtime"
) -> bool:
    """SCHED_FIFO at `priority` for the calling thread (every thread of the process with
    `every_thread`: the middleware's, started before), or back to SCHED_OTHER.

    Threads created afterwards inherit the policy (the middleware's receive threads, when
    called before rclpy.init). Without CAP_SYS_NICE (root, or an rtprio limit: ulimit -r): a
    warning naming ``program`` and `what` asked for it, False.
    """
    policy, param = (os.SCHED_FIFO, priority) if enabled else (os.SCHED_OTHER, 0)
    threads = [int(t) for t in os.listdir("/proc/self/task")] if every_thread else [0]
    try:
        for tid in threads:
            with contextlib.suppress(ProcessLookupError):  # a thread that ended meanwhile
                os.sched_setscheduler(tid, policy, os.sched_param(param))
        return True
    except (OSError, AttributeError) as exc:
        print(f"{program}: warning: {what}: {exc}; the OS's normal scheduling", file=sys.stderr)
        return False


def use_realtime_priority(program: str, priority: int) -> None:
    """A node's `realtime_priority` parameter: SCHED_FIFO at it for every thread of the
    process (0: the OS's normal scheduling, left as it is)."""
    if priority:
        set_fifo(True, program, priority=priority, every_thread=True, what="realtime_priority")


def spin(node, report, *, events: bool = False) -> None:
    """Spin `node` until the context shuts down (SIGINT, external shutdown). A sample rclpy
    fails to take is reported through `report(text)` and lost alone, not the node; while the
    context goes down it simply ends the loop.

    events: rclpy's EventsExecutor (a fraction of SingleThreadedExecutor's cost per callback,
    no wait set rebuilt each time: the control loop's round trip), through spin_once (its
    spin() fires no callbacks here). The controller and the teleoperation node use it (a 2 ms
    timer was once seen not to stop on SIGINT on a loaded machine; the teleop's 10 ms one
    stops cleanly in its tests)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    if events:
        from rclpy.experimental import EventsExecutor

        executor = EventsExecutor()
    else:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            try:
                executor.spin_once(timeout_sec=0.1)
            except RuntimeError as exc:
                if not rclpy.ok():
                    break
                try:
                    report(f"dropped a message rclpy could not take: {exc}")
                except Exception:  # noqa: BLE001 - the context went down meanwhile
                    break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        try:
            executor.shutdown(timeout_sec=1.0)
        except (KeyboardInterrupt, RuntimeError):
            pass
