"""An AMBF-style client over ROS 2: AMBF's `Client` method names on the simulator's AMBF topics.

    from ambf_client import Client            # or: from dvrk_impedance.ambf import Client

    c = Client()
    c.connect()
    base = c.get_obj_handle("top_panel")      # the multibody's root body carries its joints
    q = base.get_all_joint_pos()
    base.set_multiple_joint_effort(tau, list(range(len(tau))))
    world = c.get_obj_handle("World")
    world.enable_throttling(True); world.set_num_step_skips(5); world.update()
    c.clean_up()

The client runs its own rclpy context (on ROS_DOMAIN_ID) in one background thread: it spins a
SingleThreadedExecutor and publishes every commanded handle's Command at `rate` (AMBF's
1 kHz). Objects are found, as by AMBF's client, from the published State topics; a handle
subscribes when it is first asked for and is handed out once its first State arrived.
"""

from __future__ import annotations

import threading
import time

from dvrk_impedance.ambf.objects import RigidBody, World

__all__ = ["Client", "DEFAULT_NAMESPACE"]

DEFAULT_NAMESPACE = "/ambf/env/"
STATE_TYPES = ("ambf_msgs/msg/RigidBodyState", "ambf_msgs/msg/WorldState")


class Client:
    """AMBF's Python client, as its scripts use it, over ROS 2."""

    def __init__(
        self,
        client_name: str = "ambf_client",
        *,
        namespace: str = DEFAULT_NAMESPACE,
        rate: float = 1000.0,
    ):
        if not rate > 0:
            raise ValueError(f"rate must be > 0 [Hz], got {rate}")
        self._client_name = client_name
        self._namespace = "/" + namespace.strip("/") + "/"
        self._period = 1.0 / rate
        self._topics: dict[str, str] = {}  # object name -> State topic
        self._objects: dict[str, object] = {}  # handles handed out
        self._context = self._node = self._executor = self._thread = None
        self._running = threading.Event()
        self._world_handle = None

    # --- connection --------------------------------------------------------------------

    def connect(self, timeout: float = 10.0) -> None:
        """Start the ROS context and thread; find the objects (TimeoutError if none)."""
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        if self._context is not None:
            return
        self._context = rclpy.Context()
        rclpy.init(context=self._context)
        self._node = rclpy.create_node(self._client_name, context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._running.set()
        self._thread = threading.Thread(target=self._run, name="ambf_client", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout
        while not self._discover():
            if time.monotonic() > deadline:
                self.clean_up()
                raise TimeoutError(
                    f"no AMBF objects under {self._namespace} within {timeout} s (is the "
                    "simulator running with interfaces [.., ambf] on this ROS_DOMAIN_ID?)"
                )
            time.sleep(0.05)

    def _discover(self) -> bool:
        """Objects from the State topics now published; True once the World is seen."""
        found = {}
        for topic, types in self._node.get_topic_names_and_types():
            if not topic.startswith(self._namespace) or not topic.endswith("/State"):
                continue
            if "ambf_msgs/msg/WorldState" in types:
                found["World"] = topic
            elif "ambf_msgs/msg/RigidBodyState" in types:
                found[topic[: -len("/State")]] = topic
        self._topics.update(found)
        return "World" in found and len(found) > 1

    def refresh(self) -> None:
        self.clean_up()
        self.connect()

    def _run(self) -> None:
        """The background thread: callbacks, and the Commands published at the rate."""
        next_publish = time.monotonic()
        while self._running.is_set():
            now = time.monotonic()
            if now >= next_publish:
                for obj in list(self._objects.values()):
                    obj.run_publisher(now)
                next_publish += self._period
                if next_publish < now:  # fell behind (busy machine): no burst to catch up
                    next_publish = now + self._period
            try:
                self._executor.spin_once(timeout_sec=max(0.0, next_publish - time.monotonic()))
            except Exception:
                if self._running.is_set():
                    raise
                return

    # --- objects -----------------------------------------------------------------------

    def get_common_namespace(self) -> str:
        return self._namespace

    def get_obj_names(self) -> list[str]:
        """Every object found: 'World' and the bodies' names (`<namespace><body>`)."""
        self._discover()
        return sorted(self._topics)

    def _resolve(self, name: str) -> str | None:
        if name in self._topics:
            return name
        # The body's own name (the last path element) first, then AMBF's substring match.
        exact = [k for k in self._topics if k.rsplit("/", 1)[-1] == name]
        if len(exact) == 1:
            return exact[0]
        matches = [k for k in self._topics if name in k]
        if len(matches) == 1:
            return matches[0]
        if matches:
            raise KeyError(f"{name!r} matches several objects {matches}: give the full name")
        return None

    def get_obj_handle(self, name: str, timeout: float = 5.0):
        """The handle of object `name` (full or the body's own name; AMBF also takes a unique
        part of it); None (as AMBF's client) when no such object exists."""
        self._discover()
        key = self._resolve(name)
        if key is None:
            print(name, "NAMED OBJECT NOT FOUND")
            return None
        if key in self._objects:
            return self._objects[key]
        handle = self._make(key)
        handle._wait_for_state(lambda: True, timeout, f"no State on {self._topics[key]}")
        self._objects[key] = handle
        return handle

    def get_world_handle(self):
        return self.get_obj_handle("World")

    def get_obj_pose(self, name: str):
        handle = self.get_obj_handle(name)
        return None if handle is None else handle.get_pose()

    def _make(self, key: str):
        from ambf_msgs.msg import RigidBodyCmd, RigidBodyState, WorldCmd, WorldState
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Empty

        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        state_topic = self._topics[key]
        command_topic = state_topic[: -len("/State")] + "/Command"
        if key == "World":
            handle = World(WorldCmd())
            handle._pub = self._node.create_publisher(WorldCmd, command_topic, qos)
            handle._reset_pub = self._node.create_publisher(Empty, command_topic + "/Reset", qos)
            handle._sub = self._node.create_subscription(
                WorldState, state_topic, handle.ros_cb, qos
            )
            self._world_handle = handle
        else:
            handle = RigidBody(key, RigidBodyCmd(), RigidBodyCmd)
            handle._pub = self._node.create_publisher(RigidBodyCmd, command_topic, qos)
            handle._sub = self._node.create_subscription(
                RigidBodyState, state_topic, handle.ros_cb, qos
            )
        return handle

    def clean_up(self) -> None:
        """Stop publishing, leave ROS (the simulator's watchdogs then drop our commands)."""
        import rclpy

        self._objects.clear()
        if self._context is None:
            return
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._executor.shutdown(timeout_sec=1.0)
        self._node.destroy_node()
        rclpy.try_shutdown(context=self._context)
        self._context = self._node = self._executor = self._thread = None

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc):
        self.clean_up()
