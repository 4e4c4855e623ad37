"""Logs as loggers write them: a step test's time, input and output columns from the text a
historian, a PLC or a data logger exports (docs/method.md §16).

:func:`parse_log` (text) and :func:`read_log` (a file) read

* columns by name (the header row's) or by 1-based number; files without a header row;
* ``,`` ``;`` tab or whitespace as the delimiter (detected, or ``delimiter=``), a decimal
  comma (detected where unambiguous, or ``decimal=","``), quoted cells, any line ending, ``#``
  comment lines, and a pandas index column (an unnamed first column) as just another column;
* time as numbers in ``time_unit`` (s, ms, min, h; returned in seconds) or as ISO 8601
  date-times (seconds from the first row, time zones respected);
* repeated time stamps as an instantaneous change: the last row at an instant holds from then
  on, as a logger writes a step in two rows (before, after). When the record starts with such
  a step, the first row's input is the input before the record (:attr:`Log.initial_input`).

Every error is a :class:`~pidpole_core.exceptions.DataError` whose ``column`` is the role
(``time``, ``input``, ``output``) and whose message names the column as the file names it and
the file's line.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from .._text import short
from ..choices import LOG_DELIMITERS, LOG_TIME_UNITS
from ..exceptions import DataError, OptionError

__all__ = ["READER_OPTIONS", "Log", "decode", "parse_log", "read_log"]

#: seconds per unit of a numeric time column
SECONDS = dict(zip(LOG_TIME_UNITS, (1.0, 1e-3, 60.0, 3600.0), strict=True))
#: the delimiters by their names (``whitespace``: runs of spaces and tabs)
_DELIMITER = {",": ",", ";": ";", "tab": "\t", "whitespace": None}
#: the roles of the three columns, in the order they are given
ROLES = ("time", "input", "output")
#: the reader's options (:func:`parse_log`'s keywords): the command line's flags and the
#: HTTP route's query parameters of the same names
READER_OPTIONS = (*ROLES, "delimiter", "decimal", "time_unit")
#: data lines the delimiter and the decimal mark are detected on
_SNIFF_LINES = 50
_NUMBER = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?|[+-]?(inf|nan)", re.I)
_COMMA_NUMBER = re.compile(r"[+-]?\d+,\d+([eE][+-]?\d+)?")
_INNER_SPACE = re.compile(r"\S\s+\S")
#: what the csv module reads otherwise than a plain split: quotes, line breaks, NUL
_CSV_SPECIAL = re.compile('["\r\n\x00]')
_FIELD_LIMIT = csv.field_size_limit()
#: a line that is not a finite number ``_NUMBER`` reads with the space float() strips around it
#: (not the separators \x1c-\x1f, which str.strip takes and float does not); searched line by
#: line, so memory stays constant whatever the column's length
_FINITE = r"[^\S\n\x1c-\x1f]*[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?[^\S\n\x1c-\x1f]*"
_NOT_FINITE_LINE = re.compile(rf"^(?!{_FINITE}$)", re.M)


@dataclass(frozen=True)
class Log:
    """A step test as read from a log: ``t`` (seconds, increasing; date-times from the first
    row), ``u`` and ``y``, one row per instant.

    ``initial_input`` is the input before the record when the record starts with a logged step
    (two rows at its first instant), else ``None``; ``sample_interval`` the median spacing of
    the instants, seconds; ``lines`` the file's line of each row kept; ``columns`` the columns
    as the file names them (role -> name, or ``column N`` without a header); ``notes`` what was
    read differently from the obvious (repeated stamps, the columns taken by position).
    """

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    initial_input: float | None
    sample_interval: float
    lines: np.ndarray = field(repr=False)
    columns: dict[str, str] = field(default_factory=dict)
    delimiter: str = ","
    decimal: str = "."
    header: bool = True
    time_unit: str = "s"
    notes: list[str] = field(default_factory=list)


def read_log(path: str | Path, **options: Any) -> Log:
    """The log in the file at ``path``; ``options`` are :func:`parse_log`'s."""
    with open(path, "rb") as fh:
        return parse_log(decode(fh.read()), **options)


def decode(raw: bytes) -> str:
    """A log's text: UTF-16 by its byte-order mark, UTF-8 (with or without one), else
    Windows-1252 (what Excel writes on a western-European system)."""
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        return raw.decode("utf-16")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("cp1252", errors="replace")


def parse_log(
    text: str,
    *,
    time: str | int = "t",
    input: str | int = "u",
    output: str | int = "y",
    delimiter: str | None = None,
    decimal: str | None = None,
    time_unit: str = "s",
) -> Log:
    """Read a step test from the text of a log.

    Parameters
    ----------
    text : str
        The log: one row per line, a header row or none.
    time, input, output : str or int
        The columns: a header's name, or a 1-based number (``3`` or ``"3"``). Without a header
        row the defaults ``t, u, y`` mean columns 1, 2 and 3.
    delimiter : {",", ";", "tab", "whitespace"}, optional
        The cell delimiter; detected when not given.
    decimal : {".", ","}, optional
        The decimal mark; a comma is detected where numbers hold one and the delimiter is not.
    time_unit : {"s", "ms", "min", "h"}
        The unit of a numeric time column (ignored for date-times).

    Returns
    -------
    Log

    Examples
    --------
    >>> log = parse_log("0;20,5;1,0\\n0;50;1,0\\n1;50;1,2\\n2;50;1,9\\n", time=1, input=2, output=3)
    >>> log.t.tolist(), log.u.tolist(), log.initial_input, log.decimal
    ([0.0, 1.0, 2.0], [50.0, 50.0, 50.0], 20.5, ',')
    """
    if delimiter is not None and delimiter not in _DELIMITER:
        raise OptionError(
            "delimiter", f"must be one of {', '.join(LOG_DELIMITERS)}; got {short(delimiter)}"
        )
    if decimal is not None and decimal not in (".", ","):
        raise OptionError("decimal", f"must be '.' or ','; got {short(decimal)}")
    if time_unit not in SECONDS:
        raise OptionError(
            "time_unit", f"must be one of {', '.join(LOG_TIME_UNITS)}; got {short(time_unit)}"
        )
    # line by line from a stream rather than one splitlines(): a service parsing a large log
    # in a thread then never holds the interpreter for one long call (its health checks wait)
    stream = io.StringIO(text, newline=None)  # universal newlines: LF, CRLF and CR alone
    all_lines = [(i, line.rstrip("\n")) for i, line in enumerate(stream, start=1)]
    numbered = [(i, line) for i, line in all_lines if line.strip() and not _comment(line)]
    if not numbered:
        raise ValueError("the log is empty")
    if delimiter is None:
        delimiter = _detect_delimiter([line for _, line in numbered[: _SNIFF_LINES + 1]])
    if decimal is None:
        decimal = _detect_decimal(delimiter, [line for _, line in numbered[1 : _SNIFF_LINES + 1]])
    elif decimal == "," and delimiter == ",":
        raise OptionError("decimal", "',' needs another delimiter than ','")
    rows = [(i, _split(line, delimiter)) for i, line in numbered]
    notes: list[str] = []
    # a header row has a cell that is not a value (empty cells, as a trailing delimiter
    # leaves, are neither)
    header = any(c.strip() and not _is_value(c, decimal) for c in rows[0][1])
    if not header and len(rows) > 2 and _column_labels(rows[0][1]):
        header = True  # pandas' and numpy's default labels 0, 1, 2 (or 1, 2, 3)
        notes.append(f"line {rows[0][0]} ({', '.join(rows[0][1])}) reads as column labels")
    names = [c.strip() for c in rows[0][1]] if header else []
    if header:
        rows = rows[1:]
    else:  # numpy's savetxt writes its header as a comment: "# time input output"
        names = _comment_header(all_lines, numbered[0][0], delimiter, len(rows[0][1]))
        header = bool(names)
        if header:
            notes.append("the header is the comment line before the data")
    if not rows:
        raise ValueError("the log has a header row and no data")
    width = max(len(cells) for _, cells in rows)
    specs = {"time": time, "input": input, "output": output}
    if not header and (time, input, output) == ("t", "u", "y"):
        specs = {"time": 1, "input": 2, "output": 3}
        notes.append("no header row: time, input and output are columns 1, 2 and 3")
    index = {role: _column(role, spec, names, width) for role, spec in specs.items()}
    label = {
        role: (names[j] if j < len(names) and names[j] else f"column {j + 1}")
        for role, j in index.items()
    }

    lines = np.array([i for i, _ in rows])
    t = _time_column(rows, index["time"], label["time"], decimal, time_unit)
    u = _numbers(rows, index["input"], "input", label["input"], decimal)
    y = _numbers(rows, index["output"], "output", label["output"], decimal)
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        k = int(back[0]) + 1
        raise DataError(
            "time",
            f"{label['time']}, line {lines[k]}: time goes back ({_show(t[k])} s after "
            f"{_show(t[k - 1])} s from the first row)",
        )
    # rows at one instant: the last holds from then on (a step logged before and after)
    last = np.append(np.diff(t) > 0, True)
    repeated = int(t.size - np.count_nonzero(last))
    initial_input = None
    if repeated:
        first_group = int(np.argmax(last))  # the last row of the first instant
        if first_group > 0 and u[0] != u[first_group]:
            initial_input = float(u[0])
        notes.append(
            f"{repeated} row(s) repeat a time stamp: the last row at an instant holds from then "
            "on (a step logged before and after)"
        )
    t, u, y, lines = t[last], u[last], y[last], lines[last]
    interval = float(np.median(np.diff(t))) if t.size > 1 else math.nan
    return Log(
        t=t,
        u=u,
        y=y,
        initial_input=initial_input,
        sample_interval=interval,
        lines=lines,
        columns=label,
        delimiter=next(k for k, v in _DELIMITER.items() if v == delimiter),
        decimal=decimal,
        header=header,
        time_unit=time_unit,
        notes=notes,
    )


def _comment(line: str) -> bool:
    return line.lstrip().startswith("#")


def _column_labels(cells: Sequence[str]) -> bool:
    """Cells that are the labels 0, 1, 2, ... or 1, 2, 3, ... (a data frame's default)."""
    text = [c.strip() for c in cells]
    if not all(c.isdigit() for c in text):
        return False
    values = [int(c) for c in text]
    return len(values) >= 3 and values in (
        list(range(len(values))),
        list(range(1, len(values) + 1)),
    )


def _comment_header(
    lines: Sequence[tuple[int, str]], first_data: int, delimiter: str | None, width: int
) -> list[str]:
    """The names of a comment line just before the data, when it has one name per column."""
    before = [line for i, line in lines if i < first_data and line.strip()]
    if not before or not _comment(before[-1]):
        return []
    names = [c.strip() for c in _split(before[-1].lstrip()[1:].strip(), delimiter)]
    return names if len(names) == width and all(names) else []


def _split(line: str, delimiter: str | None) -> list[str]:
    if delimiter is None:
        return line.split()
    if line and len(line) <= _FIELD_LIMIT and not _CSV_SPECIAL.search(line):
        # no quote, line break or NUL: the csv module cuts at every delimiter, so does split
        # (a reader per line cost more than the rest of a long log's parse)
        return line.split(delimiter)
    try:
        return next(csv.reader([line], delimiter=delimiter))
    except csv.Error as exc:  # a cell past the csv module's limit (131072 characters)
        raise ValueError(f"a line the CSV reader cannot take ({exc}): not a log") from None


def _is_value(cell: str, decimal: str) -> bool:
    """A number (with ``decimal``) or an ISO 8601 date-time."""
    return _as_number(cell, decimal) is not None or _as_datetime(cell) is not None


def _as_number(cell: str, decimal: str) -> float | None:
    text = cell.strip()
    if decimal == ",":
        if "." in text:
            return None
        text = text.replace(",", ".")
    if not _NUMBER.fullmatch(text):
        return None
    return float(text)


def _as_datetime(cell: str) -> datetime | None:
    text = cell.strip()
    if len(text) < 10 or text[4] != "-":  # YYYY-MM-DD...: no number is taken for a date
        return None
    try:
        return datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        return None


def _detect_delimiter(lines: Sequence[str]) -> str | None:
    """The first of tab, ``;`` and ``,`` that is in every data line and splits each into the
    same number (>= 2) of cells, else whitespace; the first line may be a header. A comma is
    not the delimiter when a cell it makes holds a space other than a date-time's (then it is
    the decimal mark of whitespace-separated numbers: ``0,5 1,2``)."""
    data = lines[1:] if len(lines) > 1 else lines
    for delimiter in ("\t", ";", ","):
        if not all(delimiter in line for line in data):
            continue
        split = [_split(line, delimiter) for line in data]
        counts = {len(cells) for cells in split}
        if len(counts) != 1 or counts.pop() < 2:
            continue
        if delimiter == "," and any(
            _INNER_SPACE.search(c.strip()) and _as_datetime(c) is None
            for cells in split
            for c in cells
        ):
            continue
        return delimiter
    return None


def _detect_decimal(delimiter: str | None, data: Sequence[str]) -> str:
    if delimiter == ",":
        return "."
    cells = [c.strip() for line in data for c in _split(line, delimiter)]
    commas = any(_COMMA_NUMBER.fullmatch(c) for c in cells)
    points = any("." in c and _NUMBER.fullmatch(c) for c in cells)
    return "," if commas and not points else "."


def _column(role: str, spec: str | int, names: list[str], width: int) -> int:
    """The 0-based index of the column ``spec`` names."""
    text = str(spec).strip()
    if isinstance(spec, int) or text.isdigit():
        j = int(text) - 1
        if not 0 <= j < width:
            raise DataError(role, f"{text} is not a column: the log has columns 1 to {width}")
        return j
    if not names:
        raise DataError(
            role,
            f"{short(text)} names no column: the log has no header row; give its number "
            f"(1 to {width})",
        )
    for candidates in (
        [j for j, n in enumerate(names) if n == text],
        [j for j, n in enumerate(names) if n.lower() == text.lower()],
    ):
        if len(candidates) == 1:
            return candidates[0]
        if len(candidates) > 1:
            numbers = ", ".join(str(j + 1) for j in candidates)
            raise DataError(
                role, f"{short(text)} names {len(candidates)} columns ({numbers}): give its number"
            )
    listed = ", ".join(short(n) if n else "''" for n in names[:20]) + (
        ", ..." if len(names) > 20 else ""
    )
    raise DataError(
        role, f"{short(text)} is not a column; the header has {listed} (or give a column number)"
    )


def _cell(row: tuple[int, list[str]], j: int, role: str, label: str) -> str:
    line, cells = row
    if j >= len(cells):
        raise DataError(role, f"{label}, line {line}: the row has {len(cells)} cells")
    return cells[j]


def _numbers(
    rows: Sequence[tuple[int, list[str]]], j: int, role: str, label: str, decimal: str
) -> np.ndarray:
    if rows and all(j < len(cells) for _, cells in rows):
        # the whole column at once when every cell is a plain finite number (what the loop
        # below takes, value for value: the same float of the same text); else cell by cell,
        # for the message
        text = "\n".join(cells[j] for _, cells in rows)
        plain = decimal == "." or "." not in text  # a '.' is no number's with decimal ','
        if decimal == ",":
            text = text.replace(",", ".")
        if plain and _NOT_FINITE_LINE.search(text) is None:
            values = np.array(list(map(float, text.split("\n"))))
            if np.isfinite(values).all():
                return values
    out = np.empty(len(rows))
    for k, row in enumerate(rows):
        cell = _cell(row, j, role, label)
        value = _as_number(cell, decimal)
        if value is None or not math.isfinite(value):
            hint = ""
            if decimal == "." and _COMMA_NUMBER.fullmatch(cell.strip()):
                hint = " (the decimal mark was taken as '.': give the decimal option ',')"
            elif decimal == "," and "." in cell:
                hint = " (the decimal mark was taken as ','; a '.' in a number is not read)"
            raise DataError(
                role, f"{label}, line {row[0]}: {short(cell)} is not a finite number{hint}"
            )
        out[k] = value
    return out


def _time_column(
    rows: Sequence[tuple[int, list[str]]], j: int, label: str, decimal: str, unit: str
) -> np.ndarray:
    first = _cell(rows[0], j, "time", label)
    if _as_number(first, decimal) is not None:
        seconds: np.ndarray = _numbers(rows, j, "time", label, decimal) * SECONDS[unit]
        return seconds
    stamps: list[datetime] = []
    for row in rows:
        cell = _cell(row, j, "time", label)
        stamp = _as_datetime(cell)
        if stamp is None:
            raise DataError(
                "time", f"{label}, line {row[0]}: {short(cell)} is not an ISO 8601 date-time"
            )
        if (stamp.tzinfo is None) != (stamps[0].tzinfo is None if stamps else stamp.tzinfo is None):
            raise DataError(
                "time", f"{label}, line {row[0]}: time zones given on some rows and not on others"
            )
        stamps.append(stamp)
    start = stamps[0]
    return np.array([(s - start).total_seconds() for s in stamps])


def _show(value: float) -> str:
    return f"{value:.6g}"
