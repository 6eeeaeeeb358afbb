"""Helpers shared by the package's ROS nodes: message classes by type name, SCHED_FIFO."""

from __future__ import annotations

import importlib
import os
import sys
from typing import Any


def message_class(msg_type: str) -> Any:
    """'pkg/msg/Type' -> the generated Python class (ImportError / AttributeError if absent,
    ValueError if not three parts)."""
    package, kind, name = msg_type.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def set_fifo(enabled: bool, program: str) -> bool:
    """SCHED_FIFO (priority 10) for the calling thread, or back to SCHED_OTHER.

    Threads created afterwards inherit the policy (the middleware's receive threads, when
    called before rclpy.init). Without CAP_SYS_NICE: a warning naming ``program``, False.
    """
    try:
        if enabled:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        else:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        return True
    except (OSError, AttributeError) as exc:
        print(f"{program}: warning: --realtime: {exc}", file=sys.stderr)
        return False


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
