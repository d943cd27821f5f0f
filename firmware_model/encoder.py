"""Unwrapping of the wrapping encoder counter signals, shared by the speed controller
(firmware.py) and the estimator's front end (estimator.py)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Encoder:
    """Unwraps a wrapping counter signal into a running total.

    ``modulus`` is the signal's wrap (``Codec.wrap_modulus``); a step of half the
    modulus or more is taken as a step backwards."""

    modulus: int
    last: int | None = None
    total: int = 0

    def peek(self, raw: int) -> int:
        """The total that :meth:`update` would give for ``raw``, changing nothing."""
        if self.last is None:
            return self.total
        delta = (raw - self.last) % self.modulus
        if delta >= self.modulus // 2:
            delta -= self.modulus
        return self.total + delta

    def update(self, raw: int) -> int:
        self.total = self.peek(raw)
        self.last = raw
        return self.total
