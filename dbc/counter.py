"""Receiver side of the E2E Profile 1 alive counter: repeated and jumping counters."""

from __future__ import annotations

from dataclasses import dataclass, field

from dbc.codec import COUNTER_MODULO


@dataclass
class CounterCheck:
    """Accepts a counter that moves forward by 1..``max_delta`` (mod 15) from the last
    accepted one of the same message; the first frame of a message is accepted.

    A rejected counter does not move the reference (a replayed old frame cannot push the
    receiver back), but it is remembered as a resynchronisation candidate: a frame that
    follows the candidate by 1..``max_delta`` is accepted and becomes the reference, so
    after a genuine long gap the receiver loses one frame, not all of them.
    """

    max_delta: int = 3
    last: dict[str, int] = field(default_factory=dict)
    candidate: dict[str, int] = field(default_factory=dict)
    rejected: int = 0

    def _follows(self, previous: int | None, counter: int) -> bool:
        if previous is None:
            return False
        return 0 < (counter - previous) % COUNTER_MODULO <= self.max_delta

    def ok(self, name: str, counter: int) -> bool:
        previous = self.last.get(name)
        if previous is None or self._follows(previous, counter) or \
                self._follows(self.candidate.get(name), counter):
            self.last[name] = counter
            self.candidate.pop(name, None)
            return True
        self.candidate[name] = counter
        self.rejected += 1
        return False
