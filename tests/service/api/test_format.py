"""The page's number formatter (``api/static/format.js``), run by Node.js: exponents of every
length keep every digit (it once cut 3.411e-20 to 3.411e-2). References: the numbers written
out by hand."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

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
