"""``pidpole convert`` (:mod:`pidpole_core.cli.convert`), run as users run it."""

import json

import pytest

from ._run import assert_usage_error, run


def test_convert_json_and_text():
    out = run("convert", "--gains", "2", "0.5", "1", "--filter-n", "10", "--ts", "0.1", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert set(doc) == {
        "parallel", "standard", "series", "series_note", "Tf", "units", "discrete", "warnings",
    }  # fmt: skip
    assert doc["standard"] == {"Kc": 2.0, "Ti": 4.0, "Td": 0.5} and doc["Tf"] == pytest.approx(0.05)
    assert set(doc["discrete"]) == {"Ts", "method", "b", "a", "poles", "position", "velocity"}
    assert doc["discrete"]["a"][0] == 1.0 and len(doc["discrete"]["b"]) == 3
    text = run("convert", "--gains", "1", "1", "1")
    assert text.returncode == 0 and "series    none: no series form" in text.stdout


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["convert", "--gains", "0", "1", "1"], "Kp != 0"),
        (["convert", "--gains", "1", "1", "1", "--ts", "0.1", "--discretization", "forward"],
         "not causal"),
        (["convert", "--gains", "1", "1", "1", "--filter-n", "5", "--filter-tf", "1"],
         "not allowed with"),
        (["convert", "--gains", "1", "1", "1", "--ts", "-1"], "--ts must be"),
        # Ts = 1e300: the coefficients overflow (they printed as NaN once)
        (["convert", "--gains", "1", "1", "1", "--ts", "1e300"], "--ts gives non-finite"),
    ],
)  # fmt: skip
def test_convert_bad_input_exit_2(args, fragment):
    assert_usage_error(run(*args), fragment)


def test_a_filter_faster_than_half_the_sample_period_is_warned_of():
    # Tf = Td / N = 1/10 = 0.1 s against Ts / 2 = 0.5 s
    out = run("convert", "--gains", "1", "1", "1", "--ts", "1", "--filter-n", "10")
    assert out.returncode == 0
    assert (
        "pidpole: warning: the derivative filter Tf = 0.1 is faster than half the sample "
        "period (0.5)" in out.stderr
    )
    doc = json.loads(run("convert", "--gains", "1", "1", "1", "--ts", "1", "--filter-n", "10",
                         "--json").stdout)  # fmt: skip
    assert any("faster than half the sample period" in w for w in doc["warnings"])
