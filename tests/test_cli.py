"""The command line, run as users run it: a subprocess of the installed console script."""

import json
import shutil
import subprocess
import sys

import pytest

from pidpole_core import design, test_bench

PIDPOLE = shutil.which("pidpole") or f"{sys.executable} -m pidpole_core.cli"


def run(*args):
    cmd = [*PIDPOLE.split(), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def test_design_json_document():
    out = run(
        "design",
        "--plant",
        "G5",
        "--samples",
        "30000",
        "--seed",
        "4",
        "--preset",
        "published",
        "--json",
    )
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert list(doc)[:0] == []
    for key in (
        "plant",
        "design_space",
        "samples",
        "seed",
        "pade_order",
        "formulas",
        "counts",
        "selected",
        "robust",
        "timing",
    ):
        assert key in doc
    assert doc["plant"]["name"] == "G5" and doc["samples"] == 30000 and doc["seed"] == 4
    assert doc["pade_order"] == 3 and doc["formulas"] == "derived"
    assert (
        set(doc["counts"])
        == set(doc["selected"])
        == set(doc["robust"])
        == {"complex", "real", "mixed"}
    )
    robust = doc["robust"]["real"]
    assert {"Kp", "Ki", "Kd", "n_stable", "median_distance", "median_sq_distance", "modes"} <= set(
        robust
    )
    # the CLI is the library: same numbers
    lib = design(test_bench()["G5"], 30000, 4, preset="published").to_dict()
    assert doc["counts"] == lib["counts"] and doc["robust"] == lib["robust"]


def test_shards_do_not_change_the_cli_result():
    base = ["design", "--plant", "G9", "--samples", "140000", "--seed", "2", "--json"]
    one = json.loads(run(*base, "--shards", "1").stdout)
    seven = json.loads(run(*base, "--shards", "7").stdout)
    for doc in (one, seven):
        doc.pop("timing")
    assert one == seven


def test_explicit_plant_and_ranges():
    out = run(
        "design",
        "--K",
        "1",
        "--L",
        "1",
        "--T",
        "1",
        "--zeta-ol",
        "1",
        "--samples",
        "5000",
        "--m",
        "0.5",
        "4",
        "--zeta-cl",
        "0.5",
        "2",
        "--omega-cl",
        "0.1",
        "1",
        "--pole-types",
        "real",
        "--kp-from",
        "s1,lsq",
        "--json",
    )
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["plant"]["name"] is None
    assert doc["design_space"] == {"m": [0.5, 4.0], "zeta_cl": [0.5, 2.0], "omega_cl": [0.1, 1.0]}
    assert set(doc["counts"]) == {"real"} and set(doc["counts"]["real"]) == {"s1", "lsq"}


def test_table_output_is_readable():
    out = run("design", "--plant", "G2", "--samples", "20000", "--preset", "published")
    assert out.returncode == 0
    assert "robust gains" in out.stdout and "complex" in out.stdout


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["design", "--plant", "G10"], "unknown plant"),
        (["design", "--K", "1", "--L", "1"], "missing"),
        (["design", "--K", "0", "--L", "1", "--T", "1", "--zeta-ol", "1"], "K must be non-zero"),
        (["design", "--K", "1", "--L", "-1", "--T", "1", "--zeta-ol", "1"], "L must be >= 0"),
        (["design", "--plant", "G1", "--K", "1"], "not both"),
        (["design", "--plant", "G1", "--samples", "0"], "--samples"),
        (["design", "--plant", "G1", "--samples", "ten"], "invalid int"),
        (["design", "--plant", "G1", "--m", "5", "1"], "inverted"),
        (["design", "--plant", "G1", "--omega-cl", "nan", "1"], "finite"),
        (["design", "--plant", "G1", "--pole-types", "imaginary"], "pole_types"),
        (["design", "--plant", "G1", "--kp-from", "s7"], "kp_from"),
        (["design", "--plant", "G1", "--formulas", "printed", "--pade-order", "5"], "order 3"),
        (["design", "--plant", "G1", "--shards", "0"], "--shards"),
        (["frobnicate"], "invalid choice"),
        ([], "required"),
    ],
)
def test_bad_input_exits_2_with_one_line(args, fragment):
    out = run(*args)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith("pidpole: error:") and fragment in lines[0]
    assert "Traceback" not in out.stderr


def test_help_lists_the_options():
    out = run("design", "--help")
    assert out.returncode == 0
    for opt in (
        "--plant",
        "--samples",
        "--seed",
        "--preset",
        "--pole-types",
        "--kp-from",
        "--formulas",
        "--pade-order",
        "--shards",
        "--json",
    ):
        assert opt in out.stdout
