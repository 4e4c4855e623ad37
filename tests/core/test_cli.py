"""The command line, run as users run it: a subprocess of the installed console script."""

import json
import os
import shutil
import subprocess
import sys

import pytest

from pidpole_core import design, test_bench
from tests.helpers import DESIGN_KEYS, ROBUST_KEYS

PIDPOLE = shutil.which("pidpole") or f"{sys.executable} -m pidpole_core.cli"


def run(*args, env=None):
    cmd = [*PIDPOLE.split(), *args]
    environ = None if env is None else {**os.environ, **env}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=environ)


def assert_usage_error(out, fragment):
    """Exit status 2 and one line on stderr that says what is wrong."""
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], out.stderr
    assert "Traceback" not in out.stderr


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
    assert set(doc) == DESIGN_KEYS
    assert doc["plant"]["name"] == "G5" and doc["samples"] == 30000 and doc["seed"] == 4
    assert doc["pade_order"] == 3 and doc["formulas"] == "derived"
    assert (
        set(doc["counts"])
        == set(doc["selected"])
        == set(doc["robust"])
        == {"complex", "real", "mixed"}
    )
    assert set(doc["robust"]["real"]) == ROBUST_KEYS
    # the CLI is the library: same numbers
    lib = design(test_bench()["G5"], 30000, 4, preset="published").to_dict()
    assert doc["counts"] == lib["counts"] and doc["robust"] == lib["robust"]


def test_shards_threads_and_kernels_do_not_change_the_cli_result():
    base = ["design", "--plant", "G9", "--samples", "140000", "--seed", "2", "--json"]
    one = json.loads(run(*base, "--shards", "1").stdout)
    seven = json.loads(run(*base, "--shards", "7").stdout)
    threads = json.loads(run(*base, "--threads", "2").stdout)
    numpy_path = json.loads(run(*base, "--threads", "2", env={"PIDPOLE_KERNEL": "numpy"}).stdout)
    compiled = json.loads(run(*base, env={"PIDPOLE_KERNEL": "numba"}).stdout)
    for doc in (one, seven, threads, numpy_path, compiled):
        doc.pop("timing")
    assert one == seven == threads == numpy_path == compiled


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
        (["design", "--plant", "G1", "--K", "1"], "not both"),
        (["design", "--plant", "G1", "--samples", "0"], "--samples"),
        (["design", "--plant", "G1", "--samples", "ten"], "not a whole number"),
        (["design", "--plant", "G1", "--m", "5", "1"], "inverted"),
        (["design", "--plant", "G1", "--omega-cl", "nan", "1"], "finite"),
        (["design", "--plant", "G1", "--pole-types", "imaginary"], "--pole-types"),
        (["design", "--plant", "G1", "--kp-from", "s7"], "--kp-from"),
        (["design", "--plant", "G1", "--pade-order", "0"], "--pade-order must be >= 1"),
        (["study", "--samples", "0"], "--samples must be >= 1"),
        (["design", "--plant", "G1", "--samples", "12.5"], "not a whole number"),
        (["design", "--K", "1", "--L", "-1", "--T", "1", "--zeta-ol", "1"], "--L must be > 0"),
        (["design", "--K", "1", "--L", "0", "--T", "1", "--zeta-ol", "1"], "--L must be > 0"),
        (["design", "--plant", "G1", "--formulas", "printed", "--pade-order", "5"], "order 3"),
        (["design", "--plant", "G1", "--shards", "0"], "--shards"),
        (["design", "--plant", "G1", "--threads", "0"], "--threads"),
        (["frobnicate"], "invalid choice"),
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


def test_design_json_gains_measures_per_robust_entry():
    out = run(
        "design",
        "--plant",
        "G5",
        "--samples",
        "20000",
        "--preset",
        "published",
        "--stability",
        "exact",
        "--json",
    )
    doc = json.loads(out.stdout)
    assert doc["stability"] == "exact"
    measures = doc["robust"]["real"]["measures"]
    assert {"stable", "Ms", "Gm", "exact"} <= set(measures)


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
    "args",
    [
        ["responses", "--gains", "0.5", "0.3", "0.2", "--baselines"],
        ["pole-zero", "--gains", "0.5", "0.3", "0.2"],
        [
            "responses",
            "--gains",
            "0.5",
            "0.3",
            "0.2",
            "--u-limits",
            "-1.5",
            "1.5",
            "--setpoint-weights",
            "1",
            "0",
            "--anti-windup",
            "conditional",
        ],
        ["region", "--samples", "20000", "--preset", "published"],
        ["contours", "--gains", "0.5", "0.3", "0.2", "--grid", "3", "--measure", "Jinfd"],
    ],
)
@pytest.mark.parametrize("suffix", [".png", ".svg"])
def test_plot_writes_figures(tmp_path, args, suffix):
    target = tmp_path / f"fig{suffix}"
    out = run("plot", args[0], "--plant", "G5", *args[1:], "--out", str(target))
    assert out.returncode == 0, out.stderr
    assert target.stat().st_size > 5000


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


def test_study_json_and_rule_from_it(tmp_path):
    out = run(
        "study", "--plants", "G2,G4,G5,G7,G9", "--samples", "5000", "--seed", "4",
        "--robustness-plants", "50", "--no-cost", "--json",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert {"plants", "designs", "tuning_rules", "tests", "correlation", "cost"} <= set(doc)
    assert doc["cost"] is None
    assert set(doc["tests"]["manova_repeated"]) == {"intercept", "group"}
    path = tmp_path / "study.json"
    path.write_text(out.stdout)
    rule = run(
        "rule", "--study", str(path), "--pole-type", "real",
        "--K", "1", "--L", "0.9", "--T", "1", "--zeta-ol", "1", "--json",
    )  # fmt: skip
    assert rule.returncode == 0, rule.stderr
    got = json.loads(rule.stdout)
    # the gains are the rule's polynomials over K at x = L/T = 0.9, z = 1
    from pidpole_core.studies.rules import TERMS

    for gain, r in doc["tuning_rules"]["real"].items():
        poly = sum(
            c * float(TERMS[t](0.9, 1.0))
            for t, c in zip(r["terms"], r["coefficients"], strict=True)
        )
        assert got["gains"][gain] == pytest.approx(poly / 1.0)
    assert got["extrapolated"] is False
    assert isinstance(got["stable"], bool)


def test_study_report_and_table(tmp_path):
    out = run(
        "study", "--plants", "G2,G5", "--samples", "3000", "--robustness-plants", "20",
        "--no-cost", "--report", str(tmp_path / "rep"),
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "MANOVA" in out.stdout and "G5" in out.stdout
    assert (tmp_path / "rep" / "index.html").stat().st_size > 10_000


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["study", "--plants", "G1,G99"], "unknown plants"),
        (["study", "--samples", "0"], "samples"),
        (["study", "--report", "/etc/passwd"], "not a directory"),
        (["rule", "--plant", "G1", "--study", "/nonexistent.json"], "not a study document"),
        (["rule", "--K", "1"], "missing"),
        (["rule", "--plant", "G1", "--pole-type", "round"], "invalid choice"),
    ],
)
def test_study_and_rule_bad_input_exit_2(args, fragment):
    assert_usage_error(run(*args), fragment)


def _write_step_test(path, plant, columns=("time_s", "CV", "PV"), noise=0.005, seed=0):
    import numpy as np

    from pidpole_core.plants.identification import simulate

    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 60.0, 0.1)
    u = 20.0 + np.where(t >= 5.0, 2.0, 0.0)
    y = simulate(plant, t, u, y0=50.0) + rng.normal(0.0, noise, t.size)
    rows = "\n".join(f"{a:.2f},{b:.3f},{c:.6f}" for a, b, c in zip(t, u, y, strict=True))
    path.write_text(",".join(columns) + "\n" + rows + "\n", encoding="utf-8")


def test_identify_json_text_plot_and_the_model_in_design(tmp_path):
    plant = test_bench()["G4"]
    data = tmp_path / "step.csv"
    _write_step_test(data, plant)
    cols = ["--time", "time_s", "--input", "CV", "--output", "PV"]
    out = run("identify", str(data), *cols, "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert set(doc) == {
        "plant", "dc_gain", "structure", "lags", "stderr", "ci95", "fit", "n", "offsets",
        "warnings",
    }  # fmt: skip
    assert set(doc["plant"]) == set(doc["stderr"]) - {"dc_gain"} == {"K", "L", "T", "zeta"}
    assert doc["n"] == 600 and doc["structure"] == "underdamped"
    lo, hi = doc["ci95"]["L"]
    assert lo <= plant.L <= hi and abs(doc["dc_gain"] - plant.dc_gain) < 0.01
    model = tmp_path / "model.json"
    model.write_text(out.stdout, encoding="utf-8")
    text = run("identify", str(data), *cols, "--plot", str(tmp_path / "fit.png"))
    assert text.returncode == 0, text.stderr
    assert "NRMSE" in text.stdout and "±" in text.stdout
    assert (tmp_path / "fit.png").stat().st_size > 20000
    # the identified model feeds the other commands
    designed = run("design", "--model", str(model), "--samples", "20000", "--json")
    assert designed.returncode == 0, designed.stderr
    assert json.loads(designed.stdout)["plant"]["L"] == doc["plant"]["L"]
    metrics = run("metrics", "--model", str(model), "--gains", "0.5", "0.3", "0.2", "--json")
    assert metrics.returncode == 0 and json.loads(metrics.stdout)["plant"]["K"] == doc["plant"]["K"]


def test_reduce_by_the_half_rule():
    import numpy as np

    den = np.polymul(np.polymul([1.0, 1.0], [0.2, 1.0]), np.polymul([0.04, 1.0], [0.008, 1.0]))
    out = run("reduce", "--num", "1", "--den", *map(str, den), "--delay", "0.5", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    # Skogestad (2003), Example E1, plus the plant's own 0.5 of dead time
    assert doc["lags"] == pytest.approx([1.0, 0.22]) and doc["delay"] == pytest.approx(0.528)


@pytest.mark.parametrize(
    "content, args, fragment",
    [
        ("t,u,y\n0,0,0\n1,x,0\n", [], "column 'u', row 3"),
        ("t,u,y\n" + "".join(f"{k},1,0\n" for k in range(20)), [], "u: the input is constant"),
        ("t,u,y\n" + "".join(f"{k % 5},{k % 2},0\n" for k in range(20)), [], "time must increase"),
        ("a,b,c\n1,2,3\n", [], "no column 't'"),
        ("t,u,y\n0,0,0\n1,1,0\n", [], "at least 10 samples"),
        ("t,u,y\n0,0,0\n", ["--plot", "x.gif"], "--plot"),
    ],
)
def test_identify_bad_data_exits_2_naming_the_column_or_row(tmp_path, content, args, fragment):
    data = tmp_path / "bad.csv"
    data.write_text(content, encoding="utf-8")
    assert_usage_error(run("identify", str(data), *args), fragment)


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["identify", "/nonexistent.csv"], "No such file"),
        (["reduce", "--num", "1", "--den", "1", "1", "0"], "integrator"),
        (["design", "--model", "/nonexistent.json"], "--model"),
        (["design", "--model", "README.md"], "not a model document"),
        (["design", "--model", "x.json", "--plant", "G1"], "one of --plant, --model"),
    ],
)
def test_reduce_and_model_bad_input_exit_2(args, fragment):
    assert_usage_error(run(*args), fragment)


def test_convert_json_and_text():
    out = run("convert", "--gains", "2", "0.5", "1", "--filter-n", "10", "--ts", "0.1", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert set(doc) == {"parallel", "standard", "series", "series_note", "Tf", "units", "discrete"}
    assert doc["standard"] == {"Kc": 2.0, "Ti": 4.0, "Td": 0.5} and doc["Tf"] == pytest.approx(0.05)
    assert set(doc["discrete"]) == {"Ts", "method", "b", "a", "position", "velocity"}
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
        (["convert", "--gains", "1", "1", "1", "--ts", "-1"], "Ts"),
    ],
)  # fmt: skip
def test_convert_bad_input_exit_2(args, fragment):
    assert_usage_error(run(*args), fragment)


def test_design_to_a_robustness_target():
    out = run("design", "--plant", "G5", "--samples", "50000", "--seed", "1", "--preset",
              "published", "--max-ms", "1.6", "--json")  # fmt: skip
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["max_ms"] == 1.6 and doc["robust"]["real"]["measures"]["exact"]["Ms"] <= 1.6
    text = run("design", "--plant", "G5", "--samples", "20000", "--max-ms", "1.6", "--min-pm", "45")
    assert text.returncode == 0 and "targets Ms <= 1.6, Pm >= 45 deg" in text.stdout
    assert_usage_error(run("design", "--plant", "G5", "--max-ms", "0.5"), "--max-ms")


def test_metrics_with_a_derivative_filter():
    base = ["metrics", "--plant", "G5", "--gains", "0.5", "0.3", "0.8", "--json"]
    ideal = json.loads(run(*base).stdout)
    out = run(*base, "--filter-n", "10")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["Tf"] == pytest.approx(0.8 / 0.5 / 10) and ideal["Tf"] == 0.0
    assert doc["u_kick"] == 0.0 and doc["Jinfu"] == pytest.approx(0.5 + 0.8 / doc["Tf"], rel=1e-6)
    assert doc["exact"]["stable"] and doc["exact"]["Ms"] != ideal["exact"]["Ms"]
    assert_usage_error(run(*base, "--filter-n", "-1"), "N must be > 0")


def test_fit_rules_on_a_design_file(tmp_path):
    bench = test_bench()
    rows = "\n".join(f"{n},{0.5 + 0.1 * k},{0.2 + 0.01 * k},{1.0 + 0.05 * k * k}"
                     for k, n in enumerate(bench))  # fmt: skip
    path = tmp_path / "designs.csv"
    path.write_text("plant,Kp,Ki,Kd\n" + rows + "\n", encoding="utf-8")
    out = run("fit-rules", "--designs", str(path), "--scaling", "none", "--terms", "linear",
              "--json")  # fmt: skip
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["scaling"] == "none" and doc["n"] == 9 and set(doc["rules"]) == {"Kp", "Ki", "Kd"}
    assert set(doc["rules"]["Kp"]) == {
        "terms", "coefficients", "stderr", "rmse", "r2", "adj_r2", "n", "scaling",
    }  # fmt: skip
    text = run("fit-rules", "--designs", str(path))
    assert text.returncode == 0 and "Kdc*Ki*T = " in text.stdout
    bad = tmp_path / "bad.csv"
    bad.write_text("plant,Kp,Ki\nG1,1,2\n", encoding="utf-8")
    assert_usage_error(run("fit-rules", "--designs", str(bad)), "missing column Kd")
    few = tmp_path / "few.csv"
    few.write_text("plant,Kp,Ki,Kd\nG1,1,2,3\nG2,1,2,3\n", encoding="utf-8")
    assert_usage_error(run("fit-rules", "--designs", str(few)), "too few plants")


def test_a_model_file_of_the_wrong_shape_exits_2(tmp_path):
    path = tmp_path / "model.json"
    path.write_text('{"plant": [1, 1, 1, 1]}', encoding="utf-8")
    assert_usage_error(run("design", "--model", str(path)), "not a model document")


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


def test_progress_is_plain_lines_when_stderr_is_not_a_terminal(capsys):
    from pidpole_core.cli._output import LineProgress

    bar = LineProgress("sampling", "block", quiet=0.0, every=0.0)
    bar.total = 4
    for _ in range(4):
        bar.update(1)
    bar.close()
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[0].startswith("pidpole: sampling: 1/4 blocks (25 %)")
    assert lines[-1].endswith("done") and "4/4 blocks (100 %)" in lines[-1]
    quiet = LineProgress("sampling", "block")  # short work says nothing
    quiet.update(1)
    quiet.close()
    assert capsys.readouterr().err == ""


def test_new_users_inputs_are_taken_as_meant():
    # issue 17: `--plant g5` and `--samples 1e4` are G5 and 10000
    lower = json.loads(run("design", "--plant", "g5", "--samples", "1e4", "--json").stdout)
    exact = json.loads(run("design", "--plant", "G5", "--samples", "10000", "--json").stdout)
    for doc in (lower, exact):
        doc.pop("timing")
    assert lower == exact and lower["samples"] == 10000


def test_bare_pidpole_lists_the_commands_one_line_each():
    out = run()
    assert out.returncode == 2
    for command in ("design", "metrics", "robustness", "study", "identify", "convert", "serve",
                    "worker", "migrate"):  # fmt: skip
        assert any(line.split()[:1] == [command] for line in out.stderr.splitlines()), command


def test_help_texts_are_complete():
    assert "%%" not in run("robustness", "--help").stdout
    rule = run("rule", "--help").stdout
    assert "the pole type whose tuning rule" in rule and "(100000)" in rule
    assert "Celery log level" in run("worker", "--help").stdout


def test_a_design_without_stable_samples_says_what_to_try():
    out = run("design", "--plant", "G3", "--samples", "1000")  # the stated box
    assert out.returncode == 0
    hint = [line for line in out.stdout.splitlines() if line.startswith("hint")]
    assert hint and "--preset published" in hint[0] and "--samples" in hint[0]


def test_metrics_text_output_has_units():
    out = run("metrics", "--plant", "G5", "--gains", "0.6", "0.35", "0.3").stdout
    rows = {line.split()[0]: line for line in out.splitlines()[4:] if line.strip()}
    assert rows["Pm"].endswith("degrees") and rows["wgc"].endswith("rad / t")
    assert rows["IAE_sp"].endswith("y t")
