"""Who reads the simulator's publishers. A watched publisher is published on only while
somebody subscribes to it (serialising for no reader costs ~10-40 us each) or the recording
has it; who subscribes is re-read every PERIOD. Publishers not watched are always published."""

from __future__ import annotations

import time

PERIOD = 0.1  # [s, wall] how often the subscription counts are re-read


class Audience:
    """The watched publishers, those recorded, and which of them somebody reads."""

    def __init__(self):
        self._watched: list = []
        self._recorded: set[int] = set()
        self._listened: set[int] = set()
        self._unheard: set[int] = set()  # watched publishers without subscribers
        self._read_at = -1e9
        self.generation = 0  # counts the changes of `listened()`

    def watch(self, publisher) -> None:
        """Publish on `publisher` only while somebody subscribes (or while recording)."""
        self._watched.append(publisher)

    def record(self, publisher) -> None:
        """`publisher` is part of the recording: listened to whoever subscribes."""
        self._recorded.add(id(publisher))

    def is_recorded(self, publisher) -> bool:
        return id(publisher) in self._recorded

    def refresh(self) -> None:
        """Re-read the subscription counts at the next question (a run starting: whoever
        already listens gets every state)."""
        self._read_at = -1e9

    def listened(self) -> set[int]:
        """ids of the watched publishers to publish on or record; `generation` counts the
        changes (an adapter may cache what it derives from the set until it changes)."""
        now = time.perf_counter()
        if now - self._read_at >= PERIOD:
            subscribed = {id(p) for p in self._watched if p.get_subscription_count()}
            self._unheard = {id(p) for p in self._watched} - subscribed
            listened = subscribed | self._recorded
            if listened != self._listened:
                self._listened = listened
                self.generation += 1
            self._read_at = now
        return self._listened

    def listening(self, publisher) -> bool:
        """Whether a watched publisher has subscribers, or is part of the recording."""
        return id(publisher) in self.listened()

    def heard(self, publisher) -> bool:
        """Whether to publish on `publisher`: not watched, or subscribed to (a recorded topic
        nobody subscribes to is recorded, not published: each publish costs ~40-80 us)."""
        return id(publisher) not in self._unheard
