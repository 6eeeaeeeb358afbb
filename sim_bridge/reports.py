"""Which reports reach /<arm>/error and /<arm>/warning: a 1 kHz stream of one mistake is said
once a second, a different mistake is always said, and what was held back is counted (pure).

A report is its text and its kind (e.g. "refused:servo_cp"). The same text is said at most
once per `period`; different texts of one kind at most `burst` times per `period` (a stream
whose numbers change each period, such as clamped efforts, stays readable). What is held back
is counted per kind and said with the next report of that kind that goes out.
"""

from __future__ import annotations

from collections import deque

__all__ = ["ReportFilter", "PERIOD", "BURST"]

PERIOD = 1.0  # [s, wall]
BURST = 5  # different reports of one kind per PERIOD
_PRUNE_AT = 1000  # texts remembered before the stale ones are forgotten


class ReportFilter:
    """`admit(text, kind, now)` -> the text to publish (with what was held back), or None."""

    def __init__(self, period: float = PERIOD, burst: int = BURST):
        self.period, self.burst = float(period), int(burst)
        self._said_at: dict[str, float] = {}  # text -> wall time it last went out
        self._recent: dict[str, deque] = {}  # kind -> wall times of its last reports
        self._held: dict[str, int] = {}  # kind -> reports held back since its last one

    def admit(self, text: str, kind: str | None, now: float) -> str | None:
        """text: the report; kind: its class (None: the text is its own kind); now [s]."""
        kind = text if kind is None else kind
        recent = self._recent.setdefault(kind, deque())
        while recent and now - recent[0] >= self.period:
            recent.popleft()
        if now - self._said_at.get(text, -float("inf")) < self.period or len(recent) >= self.burst:
            self._held[kind] = self._held.get(kind, 0) + 1
            return None
        if len(self._said_at) >= _PRUNE_AT:
            self._said_at = {t: at for t, at in self._said_at.items() if now - at < self.period}
        self._said_at[text] = now
        recent.append(now)
        held = self._held.pop(kind, 0)
        if held:
            return f"{text} ({held} more of this kind dropped since the last one)"
        return text
