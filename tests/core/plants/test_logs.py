"""Logs as loggers write them (:mod:`pidpole_core.plants.logs`): synthetic logs in every format
the reader takes, made here from one known record, and the real logs of ``../shared/external/``
read as they are. References: the record the synthetic logs were written from, and for the
real logs independent least-squares fits (``scipy.optimize.curve_fit`` on the closed-form step
responses of one and two lags, written out here, not the identification's simulation)."""

from __future__ import annotations

import math
from datetime import datetime, timedelta, timezone
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import curve_fit

from pidpole_core import SOPTD
from pidpole_core.exceptions import DataError, OptionError
from pidpole_core.plants.identification import StepNotLogged, identify, simulate
from pidpole_core.plants.logs import parse_log, read_log
from tests.helpers import external

PLANT = SOPTD.from_lags(1.8, 12.0, 3.0, L=2.0)


def record(n=240, dt=0.5, step_at=10.0):
    t = np.arange(n) * dt
    u = np.where(t >= step_at, 45.0, 40.0)
    y = simulate(PLANT, t, u, y0=20.0)
    return t, u, y


def write(t, u, y, *, sep=",", decimal=".", header=("time", "CV", "PV"), stamp=None, end="\n"):
    """The record as a logger would write it."""

    def num(v: float) -> str:
        text = repr(float(v))
        return text.replace(".", ",") if decimal == "," else text

    lines = [sep.join(header)] if header else []
    for a, b, c in zip(t, u, y, strict=True):
        first = stamp(a) if stamp else num(a)
        lines.append(sep.join((first, num(b), num(c))))
    return end.join(lines) + end


FORMATS: dict[str, dict[str, Any]] = {
    "comma": {},
    "semicolon decimal comma": {"sep": ";", "decimal": ","},
    "tab, no header": {"sep": "\t", "header": None},
    "whitespace decimal comma": {"sep": "   ", "decimal": ","},
    "CR line endings": {"end": "\r"},
    "CRLF": {"end": "\r\n"},
}


@pytest.mark.parametrize("name", sorted(FORMATS))
def test_every_format_reads_back_the_record(name):
    t, u, y = record()
    options = FORMATS[name]
    text = write(t, u, y, **options)
    cols = (
        {}
        if options.get("header", True) is None
        else {"time": "time", "input": "CV", "output": "PV"}
    )
    log = parse_log(text, **cols)
    assert log.t.tolist() == t.tolist() and log.u.tolist() == u.tolist()
    assert log.y.tolist() == y.tolist()
    assert log.sample_interval == 0.5 and log.initial_input is None
    assert log.decimal == options.get("decimal", ".")
    assert log.header == (options.get("header", True) is not None)


def test_columns_by_number_and_a_pandas_index_column():
    t, u, y = record()
    body = write(t, u, y).splitlines()
    text = ",time,CV,PV\n" + "\n".join(f"{k},{line}" for k, line in enumerate(body[1:])) + "\n"
    by_name = parse_log(text, time="time", input="CV", output="PV")
    by_number = parse_log(text, time=2, input="3", output=4)
    assert by_name.t.tolist() == by_number.t.tolist() == t.tolist()
    assert by_number.columns == {"time": "time", "input": "CV", "output": "PV"}


def test_iso_time_stamps_with_time_zones_are_seconds_from_the_first_row():
    t, u, y = record(n=60, dt=30.0, step_at=300.0)
    start = datetime(2026, 3, 29, 0, 58, 0, tzinfo=timezone(timedelta(hours=1)))

    def stamp(seconds: float) -> str:  # some rows in another zone: the same instants
        moment = start + timedelta(seconds=float(seconds))
        if seconds >= 900:
            moment = moment.astimezone(timezone.utc)
        return moment.isoformat()

    log = parse_log(write(t, u, y, stamp=stamp, sep=";"), time="time", input="CV", output="PV")
    assert log.t.tolist() == t.tolist()
    naive = write(
        t,
        u,
        y,
        stamp=lambda s: (datetime(2026, 1, 1) + timedelta(seconds=float(s))).isoformat(sep=" "),
    )
    assert parse_log(naive, time="time", input="CV", output="PV").t.tolist() == t.tolist()


@pytest.mark.parametrize(("unit", "factor"), [("ms", 1e-3), ("min", 60.0), ("h", 3600.0)])
def test_numeric_time_in_other_units_is_read_in_seconds(unit, factor):
    t, u, y = record()
    log = parse_log(write(t / factor, u, y), time="time", input="CV", output="PV", time_unit=unit)
    assert np.allclose(log.t, t, rtol=1e-12, atol=1e-12)


def test_a_step_logged_as_two_rows_is_an_instantaneous_change():
    t, u, y = record()
    k = int(np.argmax(u > u[0]))  # the step: the row before it again, at its instant
    rows = write(t, u, y).splitlines()
    before = f"{float(t[k])!r},{float(u[0])!r},{float(y[k])!r}"
    text = "\n".join([*rows[: k + 1], before, *rows[k + 1 :]]) + "\n"
    log = parse_log(text, time="time", input="CV", output="PV")
    assert log.t.tolist() == t.tolist() and log.u.tolist() == u.tolist()
    assert any("repeat a time stamp" in n for n in log.notes)


def test_a_record_that_starts_with_its_step_gives_the_input_before_it():
    t, u, _ = record(step_at=0.0)  # 45 from the first row on; the logger wrote 40 first
    y = simulate(PLANT, np.r_[-1.0, t], np.r_[40.0, u], y0=20.0)[1:]  # the step at t = 0
    rows = write(t, u, y).splitlines()
    text = "\n".join([rows[0], f"0.0,40.0,{float(y[0])!r}", *rows[1:]]) + "\n"
    log = parse_log(text, time="time", input="CV", output="PV")
    assert log.initial_input == 40.0 and log.u[0] == 45.0
    res = identify(log.t, log.u, log.y, initial_input=log.initial_input, structure="overdamped")
    assert res.dc_gain == pytest.approx(PLANT.dc_gain, rel=1e-4)
    assert res.parameters["L"] == pytest.approx(PLANT.L, rel=1e-3)


def test_a_record_without_its_step_is_refused_until_the_input_before_is_given():
    t = np.arange(240) * 0.5
    u = np.full(t.size, 45.0)
    y = simulate(PLANT, np.r_[-1.0, t], np.r_[40.0, u], y0=20.0)[1:]
    log = parse_log(write(t, u, y), time="time", input="CV", output="PV")
    assert log.initial_input is None
    with pytest.raises(StepNotLogged) as caught:
        identify(log.t, log.u, log.y)
    assert caught.value.value == 45.0 and "was not logged" in str(caught.value)
    res = identify(log.t, log.u, log.y, initial_input=40.0, structure="overdamped")
    assert res.dc_gain == pytest.approx(PLANT.dc_gain, rel=1e-4)


@pytest.mark.parametrize(
    ("text", "options", "role", "message"),
    [
        ("time,CV,PV\n0,1,2\n1,2,x\n", {}, "output", "PV, line 3: 'x' is not a finite number"),
        (
            "time,CV,PV\n0,1,2\n2,1,2\n1,1,2\n",
            {},
            "time",
            "time, line 4: time goes back (1 s after 2 s",
        ),
        (
            "time,CV,PV\n0,1,2\n",
            {"time": "Tme"},
            "time",
            "'Tme' is not a column; the header has 'time', 'CV', 'PV'",
        ),
        (
            "0 1 2\n1 1 2\n",
            {"time": "t0", "input": 2, "output": 3},
            "time",
            "'t0' names no column: the log has no header row",
        ),
        (
            "time,CV,PV\n0,1,2\n",
            {"output": 7},
            "output",
            "7 is not a column: the log has columns 1 to 3",
        ),
        ("time,CV,PV\n# a comment\n\n0,1\n", {}, "output", "PV, line 4: the row has 2 cells"),
        (
            "time,CV,PV\n2026-01-01T00:00:00,1,2\nsoon,1,2\n",
            {},
            "time",
            "time, line 3: 'soon' is not an ISO 8601 date-time",
        ),
    ],
)
def test_every_error_names_the_column_and_the_line(text, options, role, message):
    cols = {"time": "time", "input": "CV", "output": "PV", **options}
    with pytest.raises(DataError) as caught:
        parse_log(text, **cols)
    assert caught.value.column == role and message in caught.value.problem


def test_bad_options_are_option_errors():
    for options, name in (({"delimiter": "|"}, "delimiter"), ({"decimal": ";"}, "decimal"),
                          ({"time_unit": "d"}, "time_unit")):  # fmt: skip
        with pytest.raises(OptionError) as caught:
            parse_log("t,u,y\n0,1,2\n", **options)
        assert caught.value.option == name


@settings(max_examples=40, deadline=None)
@given(
    sep=st.sampled_from([",", ";", "\t", " "]),
    decimal=st.sampled_from([".", ","]),
    header=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_any_format_of_random_numbers_reads_back(sep, decimal, header, seed):
    if sep == "," and decimal == ",":
        decimal = "."  # a comma cannot be both
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.1, 2.0, 30))
    u, y = rng.normal(0, 1e3, 30), rng.normal(0, 1e-3, 30)
    text = write(t, u, y, sep=sep, decimal=decimal, header=("a", "b", "c") if header else None)
    cols = {"time": "a", "input": "b", "output": "c"} if header else {}
    log = parse_log(text, **cols)
    assert log.t.tolist() == t.tolist() and log.u.tolist() == u.tolist()
    assert log.y.tolist() == y.tolist() and log.decimal == decimal


# -- the real logs, as published ----------------------------------------------------------


def two_lags(t, y0, k, tau1, tau2, du=50.0):
    """The closed-form step response of k/((tau1 s + 1)(tau2 s + 1)) to a step du at t = 0."""
    shape = 1.0 - (tau1 * np.exp(-t / tau1) - tau2 * np.exp(-t / tau2)) / (tau1 - tau2)
    return y0 + k * du * shape


def one_lag_delay(t, y0, k, L, tau, t0=24.5, du=2.0):
    x = np.clip(t - t0 - L, 0.0, None)
    return y0 + k * du * (1.0 - np.exp(-x / tau))


def test_the_tclab_step_test_as_published():
    path = external("kantor_step-test-data.csv")
    log = read_log(path, time="Time", input="Q1", output="T1")
    assert log.initial_input == 0.0 and log.u[0] == 50.0 and log.t.size == 800
    res = identify(log.t, log.u, log.y, initial_input=log.initial_input)
    assert res.structure == "overdamped" and not res.delay_estimated  # BIC: no dead time
    assert res.parameters["L"] == 0.0 and res.ci95["L"][1] > 0
    ref, _ = curve_fit(two_lags, log.t, log.y, p0=(21.0, 0.7, 140.0, 20.0))
    assert res.dc_gain == pytest.approx(ref[1], rel=0.01)
    assert res.parameters["tau1"] == pytest.approx(max(ref[2:]), rel=0.01)
    assert res.parameters["tau2"] == pytest.approx(min(ref[2:]), rel=0.01)
    # the same run with pandas' index columns reads the same
    indexed = read_log(external("kantor_Step_Test_Data.csv"), time="Time", input="Q1", output="T1")
    assert indexed.t.tolist() == log.t.tolist() and indexed.y.tolist() == log.y.tolist()


def test_the_tclab_record_whose_step_was_not_logged():
    log = read_log(external("kantor_tclab-data.csv"), time="Time", input="Q1", output="T1")
    assert log.initial_input is None and np.all(log.u == 50.0)
    with pytest.raises(StepNotLogged):
        identify(log.t, log.u, log.y)
    res = identify(log.t, log.u, log.y, initial_input=0.0)
    ref, _ = curve_fit(two_lags, log.t, log.y, p0=(23.8, 0.6, 160.0, 20.0))
    assert res.dc_gain == pytest.approx(ref[1], rel=0.01)


def test_the_gunt_lab_log_loads_without_editing():
    log = read_log(external("jeancahu_GUNT.txt"))
    assert not log.header and log.delimiter == "tab" and log.sample_interval == 0.5
    assert log.u[0] == 43.7 and log.u[-1] == 45.7
    res = identify(log.t, log.u, log.y)
    ref, _ = curve_fit(one_lag_delay, log.t, log.y, p0=(39.8, 5.0, 2.0, 30.0))
    assert res.structure == "foptd"
    assert res.dc_gain == pytest.approx(ref[1], rel=0.01)
    assert res.parameters["tau1"] == pytest.approx(ref[3], rel=0.02)
    # the gain is known to about half a per cent, the delay far worse: as the data say
    assert res.stderr["dc_gain"] / res.dc_gain < 0.01
    se_L = res.stderr["L"]
    assert se_L is not None and math.isfinite(se_L) and res.ci95["L"][0] > 0


# -- found by an independent review: layouts that were misread ------------------------------


def test_a_data_frames_default_labels_are_a_header_not_a_step():
    # pandas' DataFrame(arr).to_csv(index=False) writes "0,1,2" above the data
    t, u, y = record()
    text = "0,1,2\n" + write(t, u, y, header=None)
    log = parse_log(text, time=1, input=2, output=3)
    assert log.header and log.initial_input is None and log.t.tolist() == t.tolist()
    assert any("column labels" in n for n in log.notes)


def test_a_trailing_delimiter_does_not_make_the_first_row_a_header():
    t, u, y = record()
    text = "".join(line + ",\n" for line in write(t, u, y, header=None).splitlines())
    log = parse_log(text)
    assert not log.header and log.t.tolist() == t.tolist()


def test_a_column_number_past_a_short_header_is_read():
    log = parse_log("t,u\n" + "".join(f"{k},{k % 2},{k * 0.5},7\n" for k in range(12)), output=3)
    assert log.columns["output"] == "column 3" and log.y[2] == 1.0


def test_a_comment_line_before_the_data_is_the_header():
    t, u, y = record()
    text = "# time CV PV\n" + write(t, u, y, sep=" ", header=None)
    log = parse_log(text, time="time", input="CV", output="PV")
    assert log.header and log.t.tolist() == t.tolist()


def test_other_encodings_are_read(tmp_path):
    t, u, y = record()
    text = write(t, u, y, sep=";", decimal=",", header=("Zeit", "Stellgröße", "Temp °C"))
    for encoding in ("cp1252", "utf-16"):
        path = tmp_path / f"log-{encoding}.csv"
        path.write_bytes(text.encode(encoding))
        log = read_log(path, time="Zeit", input="Stellgröße", output="Temp °C")
        assert log.u.tolist() == u.tolist(), encoding


def test_a_name_of_two_columns_asks_for_a_number():
    with pytest.raises(DataError, match="'u' names 2 columns \\(2, 3\\): give its number"):
        parse_log("t,u,u,y\n0,1,2,3\n", input="u")


def test_a_decimal_comma_that_was_not_detected_is_named():
    rows = [f"{k};{1 if k > 3 else 0};20" for k in range(60)] + ["60;1;20,5"]
    with pytest.raises(DataError, match=r"decimal mark was taken as '\.'"):
        parse_log("t;u;y\n" + "\n".join(rows) + "\n")


# --- the fast paths: the same cells and numbers as the cell-by-cell readers ------------------

_CELL = st.text(alphabet=st.sampled_from(list('0123456789.,;\t -+eE"\r\x00ab٣ ')), max_size=12)


@settings(max_examples=300, deadline=None)
@given(cells=st.lists(_CELL, min_size=1, max_size=6), sep=st.sampled_from([",", ";", "\t"]))
def test_a_line_splits_as_the_csv_module_splits_it(cells, sep):
    # the reference: the csv module itself, one reader per line (what _split did before its
    # fast path); lines with quotes, CR or NUL take the reader, the others a plain split
    import csv

    from pidpole_core.plants.logs import _split

    line = sep.join(cells)
    try:
        want = next(csv.reader([line], delimiter=sep))
    except (csv.Error, StopIteration):
        return  # the reader's own refusals: the same code path answers them
    assert _split(line, sep) == want


_NUMBERISH = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
    st.integers(-(10**20), 10**20).map(str),
    st.sampled_from(["1e999", "-0", ".5", "5.", " 2.5 ", "1,5", "1.5e-3", "inf", "nan", "٣",
                     "+7", "1_000", "0x10", "", "1 2", "\u20072", "4\x1c", "\x1f2,5", "\v3\f",
                     "\u20285", "\x856"]),
)  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(cells=st.lists(_NUMBERISH, min_size=1, max_size=8), decimal=st.sampled_from([".", ","]))
def test_a_column_reads_as_cell_by_cell(cells, decimal):
    # the reference: _as_number on each cell (the reader's definition of a number), finite
    from pidpole_core.plants.logs import _as_number, _numbers

    rows = [(k + 2, [c]) for k, c in enumerate(cells)]
    want = [_as_number(c, decimal) for c in cells]
    try:
        got = _numbers(rows, 0, "input", "u", decimal)
    except DataError:
        assert any(v is None or not math.isfinite(v) for v in want)
        return
    assert all(v is not None and math.isfinite(v) for v in want)
    assert got.tolist() == want


def test_a_number_beside_a_separator_character_reads_as_before():
    # str.strip takes \x1c-\x1f, float() does not: the cell reader strips first
    log = parse_log("t,u,y\n0,0,0\n1,1,0.5\n2,1,0.9\x1f\n")
    assert log.y.tolist() == [0.0, 0.5, 0.9]
