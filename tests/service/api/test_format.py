"""The page's number formatter (``api/static/format.js``), run by Node.js: exponents of every
length keep every digit (it once cut 3.411e-20 to 3.411e-2). References: the numbers written
out by hand."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import require

FORMAT = Path(__file__).resolve().parents[3] / "api" / "static" / "format.js"

CASES = [
    (3.411e-20, 4, "3.411e-20"),
    (1.2345e-10, 4, "1.234e-10"),  # 1.2345e-10 lies just below the half: it rounds down
    (5.6789e10, 4, "5.679e+10"),
    (3.82e-10, 3, "3.82e-10"),
    (1e-100, 4, "1e-100"),
    (1.5e300, 4, "1.5e+300"),
    (2.5e-7, 4, "2.5e-7"),
    (0.5, 4, "0.5"),
    (100.0, 4, "100"),
    (1000.0, 3, "1e+3"),
    (0.0, 4, "0"),
    (-0.000123456, 3, "-0.000123"),
    (12.3, 4, "12.3"),
    (0.69536, 4, "0.6954"),
]


def test_numbers_keep_their_exponents():
    node = shutil.which("node")
    require(node is not None, "Node.js runs the page's formatter")
    assert node is not None
    script = (
        f"import {{ fmt }} from {json.dumps(FORMAT.as_uri())};\n"
        f"const cases = {json.dumps([[x, d] for x, d, _ in CASES])};\n"
        "console.log(JSON.stringify(cases.map(([x, d]) => fmt(x, d))));\n"
        "console.log(JSON.stringify([fmt(null), fmt(true), fmt(Infinity)]));\n"
    )
    out = subprocess.run(
        [node, "--input-type=module", "-e", script], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    shown, special = (json.loads(line) for line in out.stdout.splitlines())
    assert shown == [want for _, _, want in CASES]
    assert special == ["–", "yes", "Infinity"]


@pytest.mark.parametrize(("x", "digits", "want"), CASES)
def test_the_cases_are_the_numbers_they_print(x, digits, want):
    # the hand-written expectations read back as the numbers to their digits
    assert float(want) == pytest.approx(float(f"{x:.{digits}g}"), rel=1e-12)


def _node(script: str) -> list:
    node = shutil.which("node")
    require(node is not None, "Node.js runs the page's formatter")
    assert node is not None
    out = subprocess.run(
        [node, "--input-type=module", "-e", script], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    return [json.loads(line) for line in out.stdout.splitlines()]


def test_axis_ticks_are_round_at_least_four_and_inside_the_range():
    # ranges of every size, the data of a gain of 1e-10 among them; reference: a tick is k
    # times a step of 1, 2 or 5 times a power of ten, and [lo, hi] holds it
    rng = np.random.default_rng(5)
    ranges = []
    for _ in range(200):
        scale = 10.0 ** rng.uniform(-12, 12)
        lo = rng.uniform(-5, 5) * scale
        ranges.append([lo, lo + rng.uniform(1e-3, 10) * scale])
    ranges += [[1.5e-10, 5.5e-10], [0.0, 1.0], [-1.0, 1.0], [2.1e-10, 4.1e-10]]
    ranges += [[101.0, 103.0], [4.9, 4.901], [-3e-12, -1e-12]]  # labels once read 102, 102
    script = (
        f"import {{ tickLabel, ticks }} from {json.dumps(FORMAT.as_uri())};\n"
        f"const all = {json.dumps(ranges)}.map(([a, b]) => ticks(a, b));\n"
        "console.log(JSON.stringify(all));\n"
        "console.log(JSON.stringify(all.map((t) => t.map((v) => tickLabel(v, t[1] - t[0])))));\n"
    )
    got, labels = _node(script)
    for (lo, hi), t, shown in zip(ranges, got, labels, strict=True):
        # every label distinct and the tick's number to a small part of the step
        assert len(set(shown)) == len(shown), (lo, hi, shown)
        assert all(
            abs(float(a) - v) <= 1e-6 * (t[1] - t[0]) for a, v in zip(shown, t, strict=True)
        ), shown
        span = hi - lo
        assert 4 <= len(t) <= 12, (lo, hi, t)
        assert all(lo - 1e-6 * span <= v <= hi + 1e-6 * span for v in t), (lo, hi, t)
        step = t[1] - t[0]
        mantissa = step / 10 ** np.floor(np.log10(step))
        assert min(abs(mantissa - m) for m in (1, 2, 5, 10)) < 1e-6, (lo, hi, step)
        assert np.allclose(np.diff(t), step, rtol=1e-6)


def test_the_csv_links_cap_is_stated():
    script = (
        f"import {{ capText }} from {json.dumps(FORMAT.as_uri())};\n"
        "console.log(JSON.stringify([capText('real', 250000, 100000), capText('mixed', 116,"
        " 100000)]));\n"
    )
    [(capped, whole)] = _node(script)
    assert capped.startswith("(real poles: the first 100,000 of 250,000 rows;")
    assert whole == "(mixed poles: all 116 rows)"
