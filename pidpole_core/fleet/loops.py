"""A plant's loops as their logs: one long-format file (a row per sample, a loop-id column) or
a folder of per-loop files, read as :func:`pidpole_core.plants.logs.parse_log` reads one log.

The long file is read line by line; each loop's rows are kept as the file's text (spilled to
temporary files beyond ``spill_bytes``), so a historian export sorted by time, with every
loop's rows interleaved, is read in bounded memory; a loop's rows are parsed when it is
yielded, in the order the loops first appear. A loop whose rows cannot be read is yielded
with its ``error``: one bad loop never stops the others.
"""

from __future__ import annotations

import csv
import io  # noqa: F401 (the examples')
import math
import re
import tempfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from .._text import short
from ..exceptions import DataError, OptionError
from ..plants.logs import (
    _DELIMITER,
    SECONDS,
    _column,
    _detect_delimiter,
    _split,
    decode,
    parse_log,
)

__all__ = ["LongLog", "LoopData", "read_current", "read_folder", "read_long"]

#: bytes of loop rows held in memory before they are spilled to temporary files
SPILL_BYTES = 32 << 20
#: the longest loop id (a tag name; the service's JSON takes as long)
MAX_LOOP_ID = 128


@dataclass
class LoopData:
    """One loop's samples (``t`` seconds, ``u`` input, ``y`` output), or why they could not be
    read (``error``)."""

    loop: str
    t: np.ndarray = field(default_factory=lambda: np.empty(0))
    u: np.ndarray = field(default_factory=lambda: np.empty(0))
    y: np.ndarray = field(default_factory=lambda: np.empty(0))
    initial_input: float | None = None
    sample_interval: float = math.nan
    notes: list[str] = field(default_factory=list)
    error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "loop": self.loop,
            "t": self.t,
            "u": self.u,
            "y": self.y,
            "initial_input": self.initial_input,
            "sample_interval": self.sample_interval,
            "notes": self.notes,
            "error": self.error,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> LoopData:
        return cls(
            loop=str(d["loop"]),
            t=np.asarray(d.get("t", []), dtype=float),
            u=np.asarray(d.get("u", []), dtype=float),
            y=np.asarray(d.get("y", []), dtype=float),
            initial_input=d.get("initial_input"),
            sample_interval=float(d.get("sample_interval", math.nan)),
            notes=list(d.get("notes", [])),
            error=d.get("error"),
        )


def _from_text(loop: str, text: str, lines: list[int] | None, **options: Any) -> LoopData:
    """One loop's rows (``text``, a header line first) parsed; ``lines`` maps the text's line
    numbers back to the file's, for the messages."""
    try:
        log = parse_log(text, **options)
    except (ValueError, DataError) as exc:
        message = str(exc)
        if lines is not None:
            # parse_log names lines of the loop's text: name the file's instead
            def back(m: re.Match[str]) -> str:
                k = int(m.group(1)) - 2
                return f"line {lines[k]}" if 0 <= k < len(lines) else m.group(0)

            message = re.sub(r"line (\d+)", back, message)
        return LoopData(loop, error=message)
    return LoopData(
        loop,
        t=log.t,
        u=log.u,
        y=log.y,
        initial_input=log.initial_input,
        sample_interval=log.sample_interval,
        notes=log.notes,
    )


class LongLog:
    """The loops of a long-format log, scanned (:func:`read_long`): ``len()`` of them, and
    each parsed as it is iterated, in the order the loops first appear. Its temporary files
    are removed when the iteration ends or :meth:`close` is called (also as a context
    manager)."""

    def __init__(self, spill: _Spill, header: str, options: dict[str, Any]) -> None:
        self._spill, self._header, self._options = spill, header, options

    def __len__(self) -> int:
        return len(self._spill.order)

    @property
    def names(self) -> list[str]:
        return list(self._spill.order)

    def __iter__(self) -> Iterator[LoopData]:
        try:
            for name, (numbers, rows) in self._spill.loops():
                text = self._header + "\n" + "\n".join(rows) + "\n"
                yield _from_text(name, text, numbers, **self._options)
        finally:
            self.close()

    def close(self) -> None:
        self._spill.close()

    def __enter__(self) -> LongLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_long(
    source: str | Path | TextIO,
    *,
    loop: str | int,
    time: str | int = "t",
    input: str | int = "u",
    output: str | int = "y",
    delimiter: str | None = None,
    decimal: str | None = None,
    time_unit: str = "s",
    spill_bytes: int = SPILL_BYTES,
) -> LongLog:
    """The loops of a long-format log: a header row, then a row per sample with the loop's id
    in column ``loop`` (a header's name or a 1-based number); the other columns as
    :func:`~pidpole_core.plants.logs.parse_log` takes them. The file is read once, line by
    line; rows may come in any order of loops.

    Examples
    --------
    >>> text = "tag;t;u;y\\nA;0;0;0\\nB;0;1;0\\nA;1;1;0,5\\nB;1;1;2\\n"
    >>> log = read_long(io.StringIO(text), loop="tag")
    >>> len(log), [(d.loop, d.y.tolist()) for d in log]
    (2, [('A', [0.0, 0.5]), ('B', [0.0, 2.0])])
    """
    if isinstance(source, (str, Path)):
        with open(source, "rb") as fh:
            head = fh.read(1 << 16)
        # the logs' rules (decode): UTF-16 by its mark (an error if it is not), UTF-8 if the
        # whole file is, else Windows-1252; the file is read once more when a byte past the
        # first is not UTF-8
        first = _encoding(head)
        encodings = [(first, "strict")]
        if first != "utf-16":
            encodings.append(("cp1252", "replace"))
        for k, (encoding, errors) in enumerate(encodings):
            try:
                with open(source, encoding=encoding, errors=errors, newline="") as text:
                    return read_long(
                        text,
                        loop=loop,
                        time=time,
                        input=input,
                        output=output,
                        delimiter=delimiter,
                        decimal=decimal,
                        time_unit=time_unit,
                        spill_bytes=spill_bytes,
                    )
            except UnicodeDecodeError:
                if k == len(encodings) - 1:
                    raise
        raise AssertionError("unreachable")  # pragma: no cover
    if delimiter is not None and delimiter not in _DELIMITER:
        raise OptionError("delimiter", f"must be one of , ; tab whitespace; got {short(delimiter)}")
    lines = iter(enumerate(source, start=1))
    sniff: list[tuple[int, str]] = []
    for number, line in lines:
        if line.strip() and not line.lstrip().startswith("#"):
            sniff.append((number, line.rstrip("\r\n")))
            if len(sniff) >= 20:
                break
    if not sniff:
        raise ValueError("the log is empty")
    sniffed = [s for _, s in sniff]
    sep = _DELIMITER[delimiter] if delimiter is not None else _detect_delimiter(sniffed)
    if sep is None and delimiter is None:
        sep = _by_majority(sniffed)
    header = sniff[0]
    names = [c.strip().strip('"') for c in _split(header[1], sep)]
    key = _loop_column(loop, names)
    # the other columns and options are checked now, on the header: not once per loop later
    if decimal is not None and decimal not in (".", ","):
        raise OptionError("decimal", f"must be '.' or ','; got {short(decimal)}")
    if time_unit not in SECONDS:
        raise OptionError(
            "time_unit", f"must be one of {', '.join(SECONDS)}; got {short(time_unit)}"
        )
    for role, spec in (("time", time), ("input", input), ("output", output)):
        _column(role, spec, names, len(names))
    spill = _Spill(spill_bytes)
    try:
        for number, line in (*sniff[1:], *((n, s.rstrip("\r\n")) for n, s in lines)):
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            cells = _split(line, sep)
            if key >= len(cells) or not cells[key].strip().strip('"'):
                spill.orphans.append(number)
                continue
            name = cells[key].strip().strip('"')
            if len(name) > MAX_LOOP_ID:
                raise DataError("loop", f"line {number}: a loop id longer than {MAX_LOOP_ID} "
                                "characters")  # fmt: skip
            spill.add(name, number, line)
    except BaseException:
        spill.close()
        raise
    if spill.orphans:
        spill.close()
        raise DataError(
            "loop",
            f"{len(spill.orphans)} row(s) have no loop id in column {names[key] or key + 1} "
            f"(the first: line {spill.orphans[0]})",
        )
    if not spill.order:
        spill.close()
        raise ValueError("the log has a header row and no data")
    options = dict(time=time, input=input, output=output, decimal=decimal,
                   time_unit=time_unit, delimiter=_name(sep))  # fmt: skip
    return LongLog(spill, header[1], options)


def _by_majority(lines: list[str]) -> str | None:
    """A delimiter the header holds and most data lines hold as often (one short or broken
    row among the first lines must not make the log whitespace-separated), else ``None``."""
    header, data = lines[0], lines[1:]
    for d in ("\t", ";", ","):
        n = header.count(d)
        if n and data and sum(line.count(d) == n for line in data) >= 0.8 * len(data):
            return d
    return None


def _encoding(head: bytes) -> str:
    if head.startswith((b"\xff\xfe", b"\xfe\xff")):
        return "utf-16"
    try:
        head.decode("utf-8-sig")
        return "utf-8-sig"
    except UnicodeDecodeError as exc:
        # a multi-byte character cut by the sniffed prefix is still UTF-8
        return "utf-8-sig" if exc.start >= len(head) - 3 else "cp1252"


def _name(sep: str | None) -> str:
    return next(k for k, v in _DELIMITER.items() if v == sep)


def _loop_column(loop: str | int, names: list[str]) -> int:
    spec = str(loop).strip()
    if spec in names:
        return names.index(spec)
    if spec.isdigit() and 1 <= int(spec) <= len(names):
        return int(spec) - 1
    raise OptionError(
        "loop", f"no column {short(spec)}; the header names {', '.join(map(short, names))}"
    )


class _Spill:
    """Each loop's rows, in memory up to ``limit`` bytes in all, then in temporary files."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.order: dict[str, None] = {}
        self.rows: dict[str, list[str]] = {}
        self.numbers: dict[str, list[int]] = {}
        self.held = 0
        self.orphans: list[int] = []
        self._dir: tempfile.TemporaryDirectory[str] | None = None
        self._files: dict[str, Path] = {}

    def add(self, loop: str, number: int, line: str) -> None:
        if loop not in self.order:
            self.order[loop] = None
            self.rows[loop], self.numbers[loop] = [], []
        self.rows[loop].append(line)
        self.numbers[loop].append(number)
        self.held += len(line) + 1
        if self.held > self.limit:
            self._flush()

    def _flush(self) -> None:
        if self._dir is None:
            self._dir = tempfile.TemporaryDirectory(prefix="pidpole-fleet-")
        for loop, rows in self.rows.items():
            if not rows:
                continue
            path = self._files.setdefault(loop, Path(self._dir.name) / f"{len(self._files)}.txt")
            with open(path, "a", encoding="utf-8") as fh:
                fh.write("\n".join(rows) + "\n")
            self.rows[loop] = []
        self.held = 0

    def loops(self) -> Iterator[tuple[str, tuple[list[int], list[str]]]]:
        for loop in self.order:
            rows = self.rows[loop]
            path = self._files.get(loop)
            if path is not None:
                # split at the newlines written, nothing else (as parse_log reads lines)
                rows = path.read_text(encoding="utf-8").split("\n")[:-1] + rows
            yield loop, (self.numbers[loop], rows)

    def close(self) -> None:
        if self._dir is not None:
            self._dir.cleanup()


def read_folder(directory: str | Path, **options: Any) -> Iterator[LoopData]:
    """The loops of a folder: every file in it (sorted by name) is one loop's log, the loop
    named by the file's name without its suffix; ``options`` are :func:`parse_log`'s."""
    folder = Path(directory)
    if not folder.is_dir():
        raise OptionError("dir", f"{short(str(directory))} is not a folder")
    files = sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith("."))
    if not files:
        raise ValueError(f"the folder {short(str(directory))} holds no file")
    for path in files:
        try:
            text = decode(path.read_bytes())
        except OSError as exc:
            yield LoopData(path.stem, error=f"{path.name}: {exc.strerror or exc}")
            continue
        yield _from_text(path.stem, text, None, **options)


def read_current(source: str | Path | TextIO, loop: str = "loop") -> dict[str, tuple[float, ...]]:
    """Current controllers: a CSV with a header naming the loop column and ``Kp, Ki, Kd``
    (parallel gains), a row per loop."""
    if isinstance(source, (str, Path)):
        with open(source, encoding="utf-8-sig", newline="") as fh:
            return read_current(fh, loop)
    reader = csv.DictReader(source)
    need = [loop, "Kp", "Ki", "Kd"]
    missing = [c for c in need if c not in (reader.fieldnames or [])]
    if missing:
        raise DataError("current", f"needs the columns {', '.join(need)}; missing {missing}")
    out: dict[str, tuple[float, ...]] = {}
    for k, row in enumerate(reader, start=2):
        try:
            gains = tuple(float(row[c]) for c in ("Kp", "Ki", "Kd"))
        except (TypeError, ValueError):
            raise DataError("current", f"line {k}: Kp, Ki and Kd must be numbers") from None
        if not all(math.isfinite(g) and abs(g) <= 1e12 for g in gains):
            raise DataError("current", f"line {k}: Kp, Ki and Kd must be finite, within ±1e12")
        out[str(row[loop]).strip()] = gains
    return out
