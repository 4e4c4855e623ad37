"""A function called every few seconds in a daemon thread (the recovery sweep, the WAL
checkpoints)."""

from __future__ import annotations

import threading
from collections.abc import Callable


class Periodic:
    """``tick()`` every ``interval`` seconds in a daemon thread named ``name``, and at once
    when ``first``; :meth:`stop` ends it, waiting up to 10 s for a tick in progress. Started
    once."""

    def __init__(self, name: str, interval: float, tick: Callable[[], object], first: bool = False):
        self.name, self.interval, self.tick, self.first = name, interval, tick, first
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _loop(self) -> None:
        if self.first:
            self.tick()
        while not self._stop.wait(self.interval):
            self.tick()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name=self.name, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
