"""``pidpole identify`` and ``reduce`` (:mod:`pidpole_core.cli.identify`), run as users run them."""

import json

import pytest

from pidpole_core import test_bench

from ._run import assert_usage_error, run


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
        "plant", "dc_gain", "structure", "parameters", "lags", "stderr", "ci95", "interval",
        "covariance", "criterion", "candidates", "fit", "n", "offsets", "sample_interval",
        "warnings", "log", "foptd",
    }  # fmt: skip
    assert set(doc["plant"]) == {"K", "L", "T", "zeta"}
    assert set(doc["parameters"]) == set(doc["stderr"]) == {"dc_gain", "L", "T", "zeta"}
    assert doc["log"]["columns"] == {"time": "time_s", "input": "CV", "output": "PV"}
    assert doc["sample_interval"] == pytest.approx(0.1)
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
        ("t,u,y\n0,0,0\n1,x,0\n", [], "--input u, line 3: 'x' is not a finite number"),
        (
            "t,u,y\n" + "".join(f"{k},1,0\n" for k in range(20)),
            [],
            "--input u: the input is 1 from the first row on: the change was not logged; give "
            "the input before the record with --initial-input U",
        ),
        (
            "t,u,y\n" + "".join(f"{k % 5},{k % 2},0\n" for k in range(20)),
            [],
            "--time t, line 7: time goes back (0 s after 4 s",
        ),
        ("a,b,c\n1,2,3\n", [], "--time 't' is not a column; the header has 'a', 'b', 'c'"),
        ("1;2;3\n4;5;6\n", ["--time", "4"], "--time 4 is not a column: the log has columns 1 to 3"),
        ("0 1 2\n1 1 2\n", ["--time", "Time"], "--time 'Time' names no column: the log has no"),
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


def test_a_model_file_of_the_wrong_shape_exits_2(tmp_path):
    path = tmp_path / "model.json"
    path.write_text('{"plant": [1, 1, 1, 1]}', encoding="utf-8")
    assert_usage_error(run("design", "--model", str(path)), "not a model document")


def test_the_readmes_real_log_path_runs_on_the_tclab_log_as_published(tmp_path):
    # the README's commands, as written, on the TCLab step test read from where it lies
    import re
    import shlex
    import subprocess
    from pathlib import Path

    from tests.helpers import external

    from ._run import PIDPOLE

    log = external("kantor_step-test-data.csv")
    readme = (Path(__file__).resolve().parents[3] / "README.md").read_text(encoding="utf-8")
    section = readme[readme.index("A real log, as its logger wrote it") :]
    block = re.search(r"```sh\n(.*?)```", section, flags=re.S)
    assert block is not None
    for line in block.group(1).strip().splitlines():
        command = line.replace("scripts/pidpole", PIDPOLE).replace(
            "step-test-data.csv", shlex.quote(str(log))
        )
        out = subprocess.run(
            command, shell=True, cwd=tmp_path, capture_output=True, text=True, timeout=300
        )
        assert out.returncode == 0, (command, out.stderr)
    assert "designing with L = 0.5 s" in out.stderr  # the last command: the design
    model = tmp_path / "heater.json"
    designed = run("design", "--model", str(model), "--samples", "50000", "--seed", "1", "--json")
    doc = json.loads(designed.stdout)
    assert doc["plant"]["L"] == 0.5 and "half the data's sample interval" in doc["notes"][0]
    for controller in doc["robust"].values():
        if controller is not None:
            gains = (controller["Kp"], controller["Ki"], controller["Kd"])
            assert all(isinstance(g, float) and abs(g) < 1e12 for g in gains), gains


def test_reduce_records_the_first_order_model_and_compare_uses_it(tmp_path):
    # Skogestad's Example E4, factored: SOPTD tau1 2, tau2 1.2, theta 0.77; FOPTD 2.5, 1.47
    out = run(
        "reduce", "--lags", "2", "1", "0.4", "0.2", "0.05", "0.05", "0.05",
        "--lead-zeros", "-0.3", "0.08", "--json",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["foptd"] == pytest.approx({"dc_gain": 1.0, "T": 2.5, "L": 1.47})
    text = run("reduce", "--lags", "2", "1", "0.4", "--gain", "3")
    # lags 2, 1, 0.4: first order T = 2 + 1/2, L = 1/2 + 0.4
    assert "first order  k 3   T 2.5   L 0.9" in text.stdout, text.stdout
    model = tmp_path / "e4.json"
    model.write_text(out.stdout, encoding="utf-8")
    cmp = run("compare", "--model", str(model), "--samples", "2000", "--json", "--no-progress")
    assert cmp.returncode == 0, cmp.stderr
    got = json.loads(cmp.stdout)
    Tf, Lf = 2.5, 1.47  # AMIGO by hand on the original plant's first-order model
    kc = 0.2 + 0.45 * Tf / Lf
    ti = Lf * (0.4 * Lf + 0.8 * Tf) / (Lf + 0.1 * Tf)
    assert got["controllers"]["AMIGO"]["gains"]["Kp"] == pytest.approx(kc)
    assert got["controllers"]["AMIGO"]["gains"]["Ki"] == pytest.approx(kc / ti)
    assert any("original plant" in n for n in got["notes"])
    # the design inside the comparison takes the same first-order model (the rule applied once)
    assert got["design"]["classical"]["AMIGO"]["gains"]["Kp"] == pytest.approx(kc)
    assert got["design"]["plant"]["foptd"] == pytest.approx({"dc_gain": 1.0, "T": 2.5, "L": 1.47})
    design = run("design", "--model", str(model), "--samples", "2000", "--json", "--no-progress")
    assert json.loads(design.stdout)["classical"]["AMIGO"]["gains"]["Ki"] == pytest.approx(kc / ti)
    # SIMC in Skogestad's series form (E4: Kc 1.30, tauI 2, tauD 1.2)
    assert got["controllers"]["SIMC"]["series"] == pytest.approx(
        {"Kc": 2 / 1.54, "Ti": 2.0, "Td": 1.2}
    )
    assert got["design"]["classical"]["SIMC"]["series"] == got["controllers"]["SIMC"]["series"]
    tight = run("compare", "--model", str(model), "--samples", "2000", "--no-progress")
    assert "series form: Kc 1.2987" in tight.stdout, tight.stdout
    assert f"recommended  {got['recommended']['controller']}:" in tight.stdout
    # every column apart, whatever the numbers' width
    row = next(ln for ln in tight.stdout.splitlines() if ln.strip().startswith("AMIGO "))
    assert float(row.split()[1]) == pytest.approx(kc, rel=1e-4)
    assert row.split()[-1] == "rule"  # the "from" column: a classical rule
    robust_rows = [
        ln.split() for ln in tight.stdout.splitlines() if ln.strip().split(" ")[0] in
        ("robust-complex", "robust-real", "robust-mixed")
    ]  # fmt: skip
    assert robust_rows and all(r[-1] in ("centroid", "nearest") for r in robust_rows)
    smooth = run(
        "compare", "--model", str(model), "--samples", "2000", "--no-progress",
        "--simc-tauc", "1.54", "--json",
    )  # fmt: skip
    series = json.loads(smooth.stdout)["controllers"]["SIMC"]["series"]
    assert series["Kc"] == pytest.approx(2 / (1.54 + 0.77))
    assert_usage_error(
        run("compare", "--plant", "G3", "--simc-tauc", "0", "--samples", "100"), "--simc-tauc"
    )


def test_an_identified_first_order_model_carries_itself_for_the_rules(tmp_path):
    from pidpole_core import SOPTD

    data = tmp_path / "fo.csv"
    _write_step_test(data, SOPTD.from_lags(2.0, 4.0, 0.004, L=1.0), columns=("t", "u", "y"))
    out = run("identify", str(data), "--structure", "foptd", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["foptd"]["dc_gain"] == pytest.approx(doc["dc_gain"])
    assert doc["foptd"]["T"] == pytest.approx(doc["parameters"]["tau1"])
    assert doc["foptd"]["L"] == pytest.approx(doc["plant"]["L"])
    assert doc["foptd"]["T"] == pytest.approx(4.0, rel=0.05)
