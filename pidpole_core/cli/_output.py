"""Output: JSON documents, numbers as text, progress bars on stderr."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from typing import Any

from ..serialize import jsonable


def print_json(doc: Any) -> None:
    print(json.dumps(jsonable(doc), allow_nan=False))


def fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


class LineProgress:
    """Progress as plain lines on stderr, for logs and pipes (where a bar would be noise):
    nothing during the first ``quiet`` seconds, then a line at most every ``every`` seconds,
    and a last one when the work ends. Has the part of tqdm's interface the commands use."""

    def __init__(self, desc: str, unit: str, quiet: float = 2.0, every: float = 2.0):
        self.desc, self.unit = desc, unit
        self.total: int | None = None
        self.n = 0
        self.postfix = ""
        self.start = time.monotonic()
        self.quiet, self.every = quiet, every
        self.last: float | None = None

    def _line(self) -> str:
        done = f"{self.n}/{self.total}" if self.total else str(self.n)
        pct = f" ({100 * self.n / self.total:.0f} %)" if self.total else ""
        tail = f", {self.postfix}" if self.postfix else ""
        elapsed = time.monotonic() - self.start
        return f"pidpole: {self.desc}: {done} {self.unit}s{pct}{tail}, {elapsed:.0f} s"

    def update(self, k: int = 1) -> None:
        self.n += k
        now = time.monotonic()
        due = self.last is None or now - self.last >= self.every
        if now - self.start >= self.quiet and due:
            print(self._line(), file=sys.stderr, flush=True)
            self.last = now

    def set_postfix_str(self, text: str) -> None:
        self.postfix = text

    def close(self) -> None:
        if self.last is not None:  # it spoke: say that it finished
            print(self._line() + ", done", file=sys.stderr, flush=True)


def progress_bar(args: argparse.Namespace, desc: str, unit: str) -> Any:
    """Progress on stderr: a tqdm bar on a terminal, plain lines otherwise (only for work
    longer than 2 s), nothing with ``--no-progress``."""
    if getattr(args, "no_progress", False):
        return None
    if not sys.stderr.isatty():
        return LineProgress(desc, unit)
    from tqdm import tqdm

    return tqdm(total=None, unit=unit, file=sys.stderr, leave=False, desc=desc)


def advance(bar: Any) -> Callable[[int, int], None]:
    """A library ``progress(done, total)`` callback that moves ``bar`` (None: does nothing)."""

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.total = total
            bar.update(done - bar.n)

    return progress


def step_bar(args: argparse.Namespace, total: int, desc: str) -> tuple[Any, Callable[[str], None]]:
    """A bar of ``total`` named steps and the callback that advances it."""
    bar = progress_bar(args, desc, "step")
    if bar is not None:
        bar.total = total

    def step(message: str) -> None:
        if bar is not None:
            bar.set_postfix_str(message)
            bar.update(1)

    return bar, step
