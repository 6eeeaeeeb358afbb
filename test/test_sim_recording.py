"""The simulator's own recording from two threads (realtime: the physics thread writes the
states, the executor's thread the commands it receives): every message lands, the bag reads
back whole. The bare BagWriter is not thread-safe: a chunk compressed in one thread while the
other appended to it raised BufferError and stopped the simulator."""

import threading

from dvrk_impedance.bags import BagWriter, read_bag
from sim_bridge.recording import _LockedWriter

N = 4000


def _hammer(writer, tmp_path):
    """Two threads writing N messages each on their topics, small chunks (compressed often);
    returns the exceptions raised."""
    writer.add_topic("/a", "std_msgs/msg/String")
    writer.add_topic("/b", "std_msgs/msg/String")
    payload = b"\x00\x01\x00\x00" + b"\x40\x00\x00\x00" + b"x" * 63 + b"\x00"
    errors = []

    def run(topic, start):
        try:
            for k in range(N):
                writer.write(topic, payload, start + 2 * k)
        except Exception as exc:  # noqa: BLE001 - what a thread raised is the finding
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(t, s)) for t, s in (("/a", 0), ("/b", 1))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return errors


def test_two_threads_write_every_message(tmp_path):
    path = tmp_path / "shared.mcap"
    writer = _LockedWriter(BagWriter(path, chunk_size=512, chunk_span=None))
    assert _hammer(writer, tmp_path) == []
    counts = writer.close()
    assert counts == {"/a": N, "/b": N}
    bag = read_bag(path)
    assert not bag.truncated
    assert len(bag.topic("/a").messages) == N and len(bag.topic("/b").messages) == N
