"""Processes and peers for the tests over real DDS.

`NodeProcess` starts one of the package's executables in its own process group (the venv's
Python re-executes itself once, so the child pid is not the node's) and stops it with SIGINT,
waiting for a clean exit: a SIGKILLed node leaves /dev/shm/fastrtps_* behind. `Peer` is the
test's own rclpy node, in its own context on the test's ROS domain.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor


def console_script(name: str) -> list[str]:
    """An executable's command line, found the way dvrk-run finds its nodes."""
    from dvrk_impedance.experiments.runner import executable

    return executable(name)


def ros_args(**params) -> list[str]:
    """`--ros-args -p name:=value ...`; nothing without params (not every executable takes
    ROS arguments: dvrk-record's own parser refuses them)."""
    if not params:
        return []
    args = ["--ros-args"]
    for name, value in params.items():
        if isinstance(value, bool):
            value = str(value).lower()
        elif isinstance(value, (list, tuple)):
            value = "[" + ", ".join(repr(float(v)) for v in value) + "]"
        args += ["-p", f"{name}:={value}"]
    return args


class NodeProcess:
    """One executable in its own process group, its output in `log`."""

    def __init__(self, name: str, args: list[str], domain: int, log: Path, env=None):
        self.name, self.log, self.sent = name, log, set()
        self.proc = subprocess.Popen(
            [*console_script(name), *args],
            env=dict(os.environ, ROS_DOMAIN_ID=str(domain), **(env or {})),
            stdout=log.open("w"),
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    def running(self) -> bool:
        return self.proc.poll() is None

    def interrupt(self, sig=signal.SIGINT) -> None:
        """Send sig once, not waiting: several nodes then shut down at once (stop waits). A
        second SIGINT would reach a node whose shutdown restored the default handler."""
        if self.proc.poll() is None and sig not in self.sent:
            self.sent.add(sig)
            os.killpg(self.proc.pid, sig)

    def stop(self, sig=signal.SIGINT, timeout: float = 20.0) -> int:
        if self.proc.poll() is None:
            self.interrupt(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
                raise AssertionError(
                    f"{self.name} did not stop on {sig!r}: {self.output()}"
                ) from None
        return self.proc.returncode

    @staticmethod
    def stop_together(nodes) -> list[int]:
        """Stop nodes at once (each shuts down while the others do); their exit codes."""
        for node in nodes:
            node.interrupt()
        return [node.stop() for node in nodes]

    def output(self, tail: int = 3000) -> str:
        return self.log.read_text()[-tail:] if self.log.exists() else ""


def run_at_once(
    commands, timeout: float = 60.0, env=None, envs=None
) -> list[subprocess.CompletedProcess]:
    """subprocess.run of each command line, all started together (their interpreters'
    start-ups overlap on the cores), output captured as text; in the commands' order.
    env: every command's environment; envs: one per command."""
    envs = envs or [env] * len(commands)
    procs = [
        subprocess.Popen(cmd, env=e, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for cmd, e in zip(commands, envs, strict=True)
    ]
    done = []
    for proc in procs:
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            for p in procs:
                p.kill()
            raise
        done.append(subprocess.CompletedProcess(proc.args, proc.returncode, out, err))
    return done


def said(processes, tail: int = 1500) -> str:
    """The end of each process's output, one block per process, for a failure message."""
    return "".join(f"\n--- {p.name}:\n{p.output(tail)}" for p in processes)


class Peer:
    """The test's node on a ROS domain: subscriptions, publishers and spinning until done."""

    def __init__(self, domain: int, name: str = "test_peer"):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, condition, timeout: float, what: str, processes=()):
        """Spin until condition() holds; fail naming `what` and showing what the processes said."""
        deadline = time.monotonic() + timeout
        while not condition():
            for p in processes:
                if not p.running():
                    raise AssertionError(f"{p.name} exited while waiting for {what}:\n{p.output()}")
            if time.monotonic() > deadline:
                raise AssertionError(
                    f"timed out after {timeout} s waiting for {what}{said(processes)}"
                )
            self.executor.spin_once(timeout_sec=0.02)

    def close(self):
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def stamp_seconds(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


__all__ = [
    "NodeProcess",
    "Peer",
    "console_script",
    "ros_args",
    "run_at_once",
    "stamp_seconds",
    "signal",
]
