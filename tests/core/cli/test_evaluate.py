"""``pidpole metrics`` and ``robustness`` (:mod:`pidpole_core.cli.evaluate`),
run as users run them."""

import json

import pytest

from ._run import assert_usage_error, run


def test_metrics_json_has_every_measure_and_the_exact_block():
    out = run("metrics", "--plant", "G1", "--gains", "1.2", "0.5", "4.5", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    for key in (
        "J2d",
        "Jinfd",
        "J2u",
        "Jinfu",
        "J2n",
        "Jinfn",
        "J2e",
        "Jinfe",
        "Gm",
        "Pm",
        "wgc",
        "Ms",
        "Mt",
        "u_kick",
        "IAE_sp",
        "ISE_sp",
        "ITAE_sp",
        "IAE_ld",
        "ISE_ld",
        "ITAE_ld",
        "stable",
    ):
        assert key in doc, key
    assert set(doc["exact"]) == {"stable", "Gm", "Pm", "wgc", "Ms", "Mt"}
    assert doc["exact"]["Gm"] == pytest.approx(3.141592653589793, rel=1e-9)  # SIMC: Gm = pi


def test_metrics_of_an_unstable_loop_is_valid_json_with_nulls():
    out = run("metrics", "--plant", "G8", "--gains", "5", "1", "2", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)  # strict JSON: no Infinity
    assert doc["stable"] is False and doc["Ms"] is None and doc["exact"]["stable"] is False


def test_robustness_and_compare_json():
    out = run(
        "robustness", "--plant", "G4", "--gains", "0.3", "0.3", "0.9", "--plants", "200", "--json"
    )
    doc = json.loads(out.stdout)
    assert len(doc["levels"]) == 19 and 0 <= doc["pade"]["max_allowable"] <= 0.95
    assert len(doc["exact"]["stable_fraction"]) == 19
    out = run("compare", "--plant", "G4", "--samples", "20000", "--preset", "published", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert {"SIMC", "AMIGO", "IMC", "robust-real"} <= set(doc["controllers"])
    row = doc["controllers"]["SIMC"]
    assert {"gains", "measures", "max_allowable_perturbation"} <= set(row)


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["metrics", "--plant", "G1"], "--gains"),
        (["metrics", "--plant", "G1", "--gains", "1", "inf", "1"], "finite"),
        (["metrics", "--plant", "G1", "--gains", "1", "1", "1", "--pade-order", "0"], "pade"),
        (["robustness", "--plant", "G1", "--gains", "1", "1", "1", "--plants", "0"], "--plants"),
        (["plot", "region", "--plant", "G1", "--out", "x.gif"], ".png"),
        (["plot", "responses", "--plant", "G1", "--out", "x.png"], "--gains"),
        (
            [
                "plot",
                "contours",
                "--plant",
                "G1",
                "--gains",
                "1",
                "1",
                "1",
                "--measure",
                "X",
                "--out",
                "x.png",
            ],
            "--measure",
        ),
        (
            [
                "plot",
                "responses",
                "--plant",
                "G1",
                "--gains",
                "1",
                "1",
                "1",
                "--out",
                "/nonexistent/dir/x.png",
            ],
            "cannot write",
        ),
        (["design", "--plant", "G1", "--stability", "rough"], "invalid choice"),
    ],
)
def test_new_commands_bad_input_exit_2(args, fragment):
    assert_usage_error(run(*args), fragment)


def test_metrics_with_a_derivative_filter():
    base = ["metrics", "--plant", "G5", "--gains", "0.5", "0.3", "0.8", "--json"]
    ideal = json.loads(run(*base).stdout)
    out = run(*base, "--filter-n", "10")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["Tf"] == pytest.approx(0.8 / 0.5 / 10) and ideal["Tf"] == 0.0
    assert doc["u_kick"] == 0.0 and doc["Jinfu"] == pytest.approx(0.5 + 0.8 / doc["Tf"], rel=1e-6)
    assert doc["exact"]["stable"] and doc["exact"]["Ms"] != ideal["exact"]["Ms"]
    assert_usage_error(run(*base, "--filter-n", "-1"), "--filter-n must be > 0")


def test_robustness_iso_prints_its_grids_in_text_and_checks_the_measure_first():
    out = run("robustness", "--plant", "G5", "--gains", "0.6", "0.35", "0.3", "--iso",
              "--grid", "3", "--plants", "50", "--measure", "Mt")  # fmt: skip
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert "iso-performance grids of Mt" in text
    for header in ("T \\ L", "zeta \\ L", "zeta \\ T"):
        assert header in text
    # the grid's centre is the nominal plant: its Mt is the one metrics prints
    metrics = run("metrics", "--plant", "G5", "--gains", "0.6", "0.35", "0.3", "--json")
    mt = json.loads(metrics.stdout)["Mt"]
    rows = [line.split() for line in text.splitlines() if line.strip().startswith("1 ")]
    assert rows and f"{mt:.3g}" in rows[0], (rows, mt)
    assert_usage_error(
        run("robustness", "--plant", "G5", "--gains", "1", "1", "1", "--iso", "--measure", "x"),
        "--measure",
    )


def test_metrics_text_output_has_units():
    out = run("metrics", "--plant", "G5", "--gains", "0.6", "0.35", "0.3").stdout
    rows = {line.split()[0]: line for line in out.splitlines()[4:] if line.strip()}
    assert rows["Pm"].endswith("degrees") and rows["wgc"].endswith("rad / t")
    assert rows["IAE_sp"].endswith("y t")
