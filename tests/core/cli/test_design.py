"""``pidpole design``, ``compare`` and ``plot`` (:mod:`pidpole_core.cli.design`),
run as users run them."""

import json

import pytest

from pidpole_core import SOPTD, design, test_bench
from tests.helpers import DESIGN_KEYS, ROBUST_KEYS

from ._run import assert_usage_error, run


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


def test_table_output_says_what_decides_with_the_json_documents_numbers():
    args = ("design", "--plant", "G5", "--samples", "20000", "--preset", "published")
    out = run(*args)
    doc = json.loads(run(*args, "--json").stdout)
    assert out.returncode == 0
    lines = out.stdout.splitlines()
    at = next(i for i, ln in enumerate(lines) if ln.strip().startswith("pole type  expr"))
    head = lines[at].split()
    assert head[3:] == ["Kp", "Ki", "Kd", "Kc", "Ti", "Td", "Ms", "Pm", "Gm", "exact", "stable",
                        "modes", "from"]  # fmt: skip
    assert "centroid of the selected expression's stable samples" in out.stdout
    for pt, r in doc["robust"].items():
        row = next(ln.split() for ln in lines[at:] if ln.strip().startswith(f"{pt} "))
        # pole type, expr, Kp Ki Kd, Kc Ti Td, Ms Pm Gm, exact, kept, modes
        assert float(row[2]) == pytest.approx(r["Kp"], rel=1e-4)
        assert float(row[8]) == pytest.approx(r["measures"]["exact"]["Ms"], rel=5e-3)
        assert row[11] == ("stable" if r["measures"]["exact"]["stable"] else "UNSTABLE")
        assert row[14] == "centroid"
        negative = r["standard"]["Kc"] < 0 or r["standard"]["Ti"] < 0 or r["standard"]["Td"] < 0
        flagged = f"{pt}: negative Kc, Ti or Td" in out.stdout
        assert flagged == negative, pt
    # G5's complex centroid has negative Kc, Ti, Td (the issue's finding): flagged
    assert doc["robust"]["complex"]["standard"]["Kc"] < 0
    rec = doc["recommended"]
    assert f"recommended  {rec['controller']}:" in out.stdout
    assert rec["reason"] in out.stdout
    assert "s1..s4: Kp from the matched coefficient" in out.stdout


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


def test_design_to_a_robustness_target():
    out = run("design", "--plant", "G5", "--samples", "50000", "--seed", "1", "--preset",
              "published", "--max-ms", "1.6", "--json")  # fmt: skip
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["max_ms"] == 1.6 and doc["robust"]["real"]["measures"]["exact"]["Ms"] <= 1.6
    text = run("design", "--plant", "G5", "--samples", "20000", "--max-ms", "1.6", "--min-pm", "45")
    assert text.returncode == 0 and "targets Ms <= 1.6, Pm >= 45 deg" in text.stdout
    assert_usage_error(run("design", "--plant", "G5", "--max-ms", "0.5"), "--max-ms")


def test_a_design_without_stable_samples_says_what_to_try():
    out = run("design", "--plant", "G3", "--samples", "1000")  # the stated box
    assert out.returncode == 0
    hint = [line for line in out.stdout.splitlines() if line.startswith("hint")]
    assert hint and "--preset published" in hint[0] and "--samples" in hint[0]


def test_an_absolute_box_on_a_slow_plant_is_noted_and_a_model_is_sampled_at_its_scale(tmp_path):
    # lags 120 s and 30 s, L = 15 s: tau_s = 165^(2/3) 15^(1/3) = 74.19 s, far from 1 s
    slow = SOPTD.from_lags(1.0, 120.0, 30.0, L=15.0)
    flags = ["--K", str(slow.K), "--L", "15", "--T", str(slow.T), "--zeta-ol", str(slow.zeta)]
    out = run("design", *flags, "--samples", "2000", "--json", "--no-progress")
    assert out.returncode == 0, out.stderr
    assert "time scale is 74.19 s" in out.stderr and "--box-scale plant" in out.stderr
    doc = json.loads(out.stdout)
    assert doc["box_scale"] == "absolute"  # the paper's convention for --K/--L/--T
    assert any("time scale is 74.19 s" in n for n in doc["notes"])
    at_plant = run("design", *flags, "--samples", "2000", "--box-scale", "plant", "--json")
    assert "time scale" not in at_plant.stderr
    assert not any("time scale" in n for n in json.loads(at_plant.stdout)["notes"])
    cmp = run("compare", *flags, "--samples", "2000", "--json", "--no-progress")
    assert any("time scale is 74.19 s" in n for n in json.loads(cmp.stdout)["notes"])
    # an identified model's document is sampled at its own scale by default
    model = tmp_path / "slow.json"
    model.write_text(json.dumps({"plant": slow.to_dict()}), encoding="utf-8")
    by_model = run("design", "--model", str(model), "--samples", "2000", "--json")
    assert json.loads(by_model.stdout)["box_scale"] == "plant", by_model.stderr


def test_the_text_says_when_the_controller_is_the_kept_point_nearest_the_centroid(monkeypatch):
    from pidpole_core.cli.design import format_design
    from pidpole_core.tuning.pipeline import reduction

    # the centroid made to miss the target: the design falls back to the nearest kept point
    monkeypatch.setattr(reduction, "_meets_targets", lambda config, summary: False)
    res = design(test_bench()["G5"], 50_000, 1, preset="published", max_ms=1.6)
    text = format_design(res).splitlines()
    assert any("or the kept point nearest it where the centroid misses" in ln for ln in text)
    at = next(i for i, ln in enumerate(text) if ln.strip().startswith("pole type  expr"))
    assert text[at].split()[-3:] == ["kept", "modes", "from"]
    for pt, r in res.robust.items():
        row = next(ln.split() for ln in text[at:] if ln.strip().startswith(f"{pt} "))
        assert row[-1] == ("nearest" if r["robust_source"] == "nearest_kept_point" else "centroid")
    assert sum("this is the kept point nearest to it" in ln for ln in text) == 3


def _closed_loop_poles(plant, gains, delay_order=10):
    """Closed-loop poles of the PID on ``plant`` by python-control, the delay a Padé
    approximant of ``delay_order`` (an independent computation)."""
    import control

    kp, ki, kd = gains
    w0 = 1.0 / plant["T"]
    g = control.tf([plant["K"]], [1.0, 2 * plant["zeta"] * w0, w0 * w0])
    num, den = control.pade(plant["L"], delay_order)
    c = control.tf([kd, kp, ki], [1.0, 0.0])
    return control.feedback(c * g * control.tf(num, den), 1).poles()


def test_the_recommendation_is_checked_over_a_models_intervals(tmp_path):
    # the TCLab heater (a real log) has no measurable delay, but the 95 % interval of its
    # delay reaches ~2 s; SIMC, recommended for the floored delay (0.5 s), is unstable at the
    # interval's far end: the document says so (python-control confirms the instability)
    from tests.helpers import external

    model = tmp_path / "heater.json"
    log = external("kantor_step-test-data.csv")
    ident = run("identify", str(log), "--time", "Time", "--input", "Q1", "--output", "T1",
                "--json")  # fmt: skip
    assert ident.returncode == 0, ident.stderr
    model.write_text(ident.stdout)
    out = run("design", "--model", str(model), "--samples", "20000", "--seed", "1", "--json")
    assert out.returncode == 0, out.stderr
    doc, m = json.loads(out.stdout), json.loads(ident.stdout)
    said = [n for n in doc["notes"] if "95 % intervals" in n]
    assert len(said) == 1
    assert f"the recommended {doc['recommended']['controller']} is UNSTABLE" in said[0]
    assert f"pidpole certify --model {model} --region ci95" in said[0]
    g = doc["recommended"]["gains"]
    gains = (g["Kp"], g["Ki"], g["Kd"])
    far = dict(doc["plant"], L=m["ci95"]["L"][1])
    assert max(_closed_loop_poles(far, gains).real) > 0
    assert max(_closed_loop_poles(doc["plant"], gains).real) < 0  # as designed: stable
    text = run("compare", "--model", str(model), "--samples", "20000", "--seed", "1")
    assert "is UNSTABLE for some plant within the model's 95 % intervals" in text.stdout


def test_no_note_where_the_recommendation_holds_over_the_intervals(tmp_path):
    # the example log's model: its recommended controller stays stable and within Ms 2 at
    # the plants probed
    from pathlib import Path

    log = Path(__file__).resolve().parents[3] / "docs" / "examples" / "steptest.csv"
    ident = run("identify", str(log), "--time", "time_s", "--input", "CV", "--output", "PV",
                "--json")  # fmt: skip
    model = tmp_path / "model.json"
    model.write_text(ident.stdout)
    doc = json.loads(run("design", "--model", str(model), "--samples", "20000", "--seed", "1",
                         "--json").stdout)  # fmt: skip
    assert doc["recommended"]["gains"] is not None
    assert not any("95 % intervals" in n for n in doc.get("notes", []))
