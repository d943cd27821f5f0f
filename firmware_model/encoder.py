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

    def update(self, raw: int) -> int:
        if self.last is not None:
            delta = (raw - self.last) % self.modulus
            if delta >= self.modulus // 2:
                delta -= self.modulus
            self.total += delta
        self.last = raw
        return self.total
