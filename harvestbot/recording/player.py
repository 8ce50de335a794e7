"""The replay's play head: where in a recording the console is, playing at a speed or paused.

Recording time runs ``speed`` times as fast as the wall clock while playing and stands still
while paused; ``seek`` jumps (the slider); reaching the end pauses there. The wall clock is
injected, so the logic is tested without waiting. Thread-safe: the console's widgets call it
from viser's threads while the render thread reads ``now``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

#: The speeds the console offers (recording seconds per wall second).
SPEEDS = (0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0)


class Player:
    """A play head over ``[start_s, end_s]`` of robot time (see the module docstring)."""

    def __init__(
        self,
        start_s: float,
        end_s: float,
        *,
        speed: float = 1.0,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        if end_s < start_s:
            raise ValueError(f"a recording cannot end ({end_s} s) before it starts ({start_s} s)")
        self.start_s, self.end_s = start_s, end_s
        self._wall = wall
        self._lock = threading.Lock()
        self._speed = _checked(speed)
        self._at = start_s  # recording time at the anchor
        self._since: float | None = None  # wall time of the anchor while playing; None: paused

    @property
    def playing(self) -> bool:
        """Whether the play head moves (it stops by itself at the end)."""
        with self._lock:
            self._settle()
            return self._since is not None

    @property
    def speed(self) -> float:
        """Recording seconds per wall second."""
        return self._speed

    def now(self) -> float:
        """The recording time shown now."""
        with self._lock:
            return self._settle()

    def play(self) -> None:
        """Play from here (from the start again when at the end)."""
        with self._lock:
            if self._settle() >= self.end_s:
                self._at = self.start_s
            if self._since is None:
                self._since = self._wall()

    def pause(self) -> None:
        """Hold the play head where it is."""
        with self._lock:
            self._at = self._settle()
            self._since = None

    def toggle(self) -> bool:
        """Play when paused, pause when playing; returns whether it plays now."""
        if self.playing:
            self.pause()
            return False
        self.play()
        return True

    def seek(self, time_s: float) -> float:
        """Jump to ``time_s`` (clamped to the recording), playing on if it was; returns it."""
        with self._lock:
            self._settle()
            self._at = min(max(float(time_s), self.start_s), self.end_s)
            if self._since is not None:
                self._since = self._wall()
            return self._at

    def set_speed(self, speed: float) -> None:
        """Play at ``speed`` from the current position on."""
        with self._lock:
            self._at = self._settle()
            if self._since is not None:
                self._since = self._wall()
            self._speed = _checked(speed)

    def _settle(self) -> float:
        """The current time; at the end the play head stops there (lock held)."""
        if self._since is None:
            return self._at
        t = self._at + (self._wall() - self._since) * self._speed
        if t >= self.end_s:
            self._at, self._since = self.end_s, None
            return self.end_s
        return t


def _checked(speed: float) -> float:
    if not 0 < speed <= 1000:
        raise ValueError(f"a replay speed must be in (0, 1000], got {speed}")
    return float(speed)
