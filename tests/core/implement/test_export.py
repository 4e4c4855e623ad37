"""The controller as code (:mod:`pidpole_core.implement.export`, ``pidpole export``): the
reference step equals the discrete transfer function of ``convert`` (scipy's ``lfilter`` of
its coefficients: an independent computation) without limits; the compiled C header
(``gcc -std=c99 -Wall -Werror``) and the generated Python module equal the reference to 1e-9
on 10^4 random steps with saturation and set-point jumps, for every discretisation and
anti-windup mode; the Structured Text parses with an IEC 61131-3 grammar (blark)."""

from __future__ import annotations

import itertools
import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest
from scipy.signal import lfilter

from pidpole_core.choices import ANTI_WINDUP, DISCRETIZATIONS
from pidpole_core.implement.export import DiscretePid, export_code
from pidpole_core.implement.forms import discretize

from ..cli._run import assert_usage_error, run

GAINS = (1.3, 0.6, 0.45)


def _signals(n: int = 10_000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Set-point jumps and a noisy measurement that drive the controller into its limits."""
    rng = np.random.default_rng(seed)
    r = np.repeat(rng.choice([-3.0, 0.0, 1.0, 4.0], n // 250), 250)
    y = np.convolve(r, np.ones(40) / 40, mode="same") + rng.normal(0, 0.3, n)
    r[:5] = y[:5] = 0.0  # a quiet start: the reference's first sample then has no past
    return r, y


def _plant_floor(n: int = 10_000, seed: int = 0):
    """What a plant floor sends besides: manual-mode stretches (tracking a value beyond the
    limits too) and failed readings (NaN, infinities) in the measurement, the set point and
    the tracked value."""
    r, y = _signals(n, seed)
    rng = np.random.default_rng(seed + 1)
    track = np.zeros(n, bool)
    for start in rng.integers(100, n - 300, 12):
        track[start : start + rng.integers(5, 200)] = True
    values = rng.uniform(-4.0, 5.0, n)
    for arr, k in ((y, 25), (r, 6), (values, 6)):
        at = rng.integers(10, n, k)
        arr[at] = rng.choice([np.nan, np.inf, -np.inf], k)
    return r, y, track, values


@pytest.mark.parametrize("method", DISCRETIZATIONS)
def test_without_limits_the_reference_is_converts_discrete_controller(method):
    pid = DiscretePid.design(GAINS, Ts=0.05, N=8, method=method)
    rng = np.random.default_rng(1)
    e = np.concatenate([np.zeros(3), rng.normal(0, 1, 2000)])
    u = pid.simulate(e, np.zeros_like(e))  # y = 0: e = r, b = c = 1
    b, a = discretize(*GAINS, pid.Tf, pid.Ts, method)
    np.testing.assert_allclose(u, lfilter(b, a, e), rtol=1e-9, atol=1e-9)


def test_the_limits_hold_and_tracking_is_bumpless():
    pid = DiscretePid.design(GAINS, Ts=0.1, N=10, u_limits=(-1.0, 2.0))
    r, y = _signals(2000)
    u = pid.simulate(r, y)
    assert u.min() >= -1.0 and u.max() <= 2.0 and np.isclose(u, 2.0).any()
    state = pid.initial_state()
    for _ in range(20):
        manual = pid.step(state, 1.0, 0.2, track=True, track_value=0.7)
    assert manual == 0.7
    back = pid.step(state, 1.0, 0.2)  # the first automatic sample continues from 0.7
    assert abs(back - 0.7) < 0.1


CASES = list(itertools.product(DISCRETIZATIONS, ANTI_WINDUP))


def _compile(source, *extra: str):
    """``source`` compiled strictly (C99, every warning an error): the executable's path."""
    exe = source.with_suffix("")
    flags = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror"]
    cc = subprocess.run(["gcc", *flags, "-o", str(exe), str(source), *extra],
                        capture_output=True, text=True)  # fmt: skip
    assert cc.returncode == 0, cc.stderr
    return exe


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")
@pytest.mark.parametrize(("method", "anti_windup"), CASES)
def test_the_compiled_c_header_equals_the_reference(tmp_path, method, anti_windup):
    pid = DiscretePid.design(
        GAINS, Ts=0.05, N=8, method=method, setpoint_weights=(0.7, 0.0),
        u_limits=(-2.0, 3.0), anti_windup=anti_windup,
    )  # fmt: skip
    (tmp_path / "pidpole_pid.h").write_text(export_code(pid, "c"), encoding="utf-8")
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "pidpole_pid.h"\n'
        "int main(void) {\n    pidpole_pid p;\n    double r, y, v;\n    int t;\n"
        "    pidpole_pid_init(&p);\n"
        '    while (scanf("%lf %lf %d %lf", &r, &y, &t, &v) == 4) {\n'
        '        printf("%.17g\\n", t ? pidpole_pid_update(&p, r, y, 1, v)\n'
        "                               : pidpole_pid_step(&p, r, y));\n    }\n"
        "    return 0;\n}\n",
        encoding="utf-8",
    )
    exe = _compile(tmp_path / "main.c", "-O2")
    r, y, track, values = _plant_floor()
    lines = "".join(
        f"{float(a)!r} {float(b)!r} {int(f)} {float(v)!r}\n"
        for a, b, f, v in zip(r, y, track, values, strict=True)
    )
    out = subprocess.run([str(exe)], input=lines, capture_output=True, text=True, check=True)
    got = np.array([float(v) for v in out.stdout.split()])
    want = pid.simulate(r, y, track, values)
    assert np.all(np.isfinite(want)) and want.size == r.size
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(("method", "anti_windup"), CASES)
def test_the_python_module_equals_the_reference(method, anti_windup):
    pid = DiscretePid.design(
        GAINS, Ts=0.05, N=8, method=method, setpoint_weights=(1.0, 0.5),
        u_limits=(-2.0, 3.0), anti_windup=anti_windup,
    )  # fmt: skip
    namespace: dict = {}
    exec(compile(export_code(pid, "python"), "pidpole_pid.py", "exec"), namespace)
    ctrl = namespace["PidpolePid"]()
    r, y, track, values = _plant_floor()
    got = np.array([
        ctrl.track(a, b, v) if f else ctrl.step(a, b)
        for a, b, f, v in zip(r, y, track, values, strict=True)
    ])  # fmt: skip
    want = pid.simulate(r, y, track, values)
    assert np.all(np.isfinite(want))
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("anti_windup", ANTI_WINDUP)
def test_the_structured_text_parses_as_iec_61131_3(anti_windup):
    from blark import parse_source_code

    pid = DiscretePid.design(GAINS, Ts=0.1, N=10, u_limits=(0.0, 100.0), anti_windup=anti_windup)
    code = export_code(pid, "st", plant="G5", command="pidpole export ...")
    assert parse_source_code(code).exception is None
    assert "FUNCTION_BLOCK PIDPOLE_PID" in code and "track_value : LREAL" in code
    # the grammar does catch a broken block
    assert parse_source_code(code.replace("END_IF;", "END_IFF;", 1)).exception is not None


def test_the_command_line_writes_code_and_simulates_the_reference(tmp_path):
    args = ["export", "--gains", *map(str, GAINS), "--filter-n", "8", "--ts", "0.05",
            "--u-limits", "-2", "3"]  # fmt: skip
    c = run(*args, "--format", "c")
    assert c.returncode == 0 and "pidpole_pid_step" in c.stdout
    assert "made by: pidpole export --gains 1.3 0.6 0.45" in c.stdout
    out = tmp_path / "pid.py"
    assert run(*args, "--format", "python", "-o", str(out)).returncode == 0
    assert "class PidpolePid" in out.read_text(encoding="utf-8")
    data = tmp_path / "in.csv"
    r, y = _signals(500)
    data.write_text("setpoint,measurement\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in
                                                        zip(r, y, strict=True)))  # fmt: skip
    sim = run(*args, "--simulate", str(data))
    assert sim.returncode == 0, sim.stderr
    pid = DiscretePid.design(GAINS, Ts=0.05, N=8, u_limits=(-2.0, 3.0))
    np.testing.assert_allclose([float(v) for v in sim.stdout.split()], pid.simulate(r, y))
    design = tmp_path / "design.json"
    design.write_text(run("design", "--plant", "G5", "--samples", "20000", "--preset",
                          "published", "--json").stdout)  # fmt: skip
    st = run("export", "--from-design", str(design), "--ts", "0.1", "--filter-n", "10",
             "--format", "st")  # fmt: skip
    assert st.returncode == 0 and "(* plant: G5 (K 1, L 1, T 1, zeta 1) *)" in st.stdout
    # by default the controller the design recommends (SIMC here), else the robust one named
    doc = json.loads(design.read_text())
    chosen = {None: doc["recommended"]["gains"], "real": doc["robust"]["real"]}
    assert chosen[None] != chosen["real"]
    said = {}
    for pole_type, g in chosen.items():
        which = [] if pole_type is None else ["--pole-type", pole_type]
        sim = run("export", "--from-design", str(design), *which, "--ts", "0.1", "--filter-n",
                  "10", "--simulate", str(data))  # fmt: skip
        assert sim.returncode == 0, sim.stderr
        want = DiscretePid.design((g["Kp"], g["Ki"], g["Kd"]), Ts=0.1, N=10).simulate(r, y)
        np.testing.assert_array_equal([float(v) for v in sim.stdout.split()], want)
        said[pole_type] = sim.stderr
    assert doc["recommended"]["controller"] == "SIMC"
    assert "exporting SIMC, the controller the design recommends" in said[None]
    assert "exporting" not in said["real"]
    assert_usage_error(run("export", "--ts", "0.1"), "--gains")
    unfiltered = ["export", "--gains", *map(str, GAINS), "--discretization", "forward"]
    assert_usage_error(run(*unfiltered, "--ts", "0.1"), "filter")
    assert_usage_error(run(*args, "--simulate", str(tmp_path / "none.csv")), "--simulate")


def _closed_loop(plant, pid, t_end, load, setpoint):
    """The exported controller sampling the plant (exact zero-order-hold model, the delay an
    integer number of samples; a load enters with the controller's output, before the delay,
    as in :func:`~pidpole_core.analysis.timeresp.responses`)."""
    from scipy.linalg import expm

    ts, d = pid.Ts, round(plant.L / pid.Ts)
    w = plant.omega
    a = np.array([[0.0, 1.0], [-w * w, -2 * plant.zeta * w]])
    m = expm(np.block([[a, np.array([[0.0], [plant.K]])], [np.zeros((1, 3))]]) * ts)
    ad, bd = m[:2, :2], m[:2, 2]
    x, queue, state, ys = np.zeros(2), [0.0] * d, pid.initial_state(), []
    for _ in range(round(t_end / ts) + 1):
        ys.append(x[0])
        queue.append(pid.step(state, setpoint, x[0]) + load)
        x = ad @ x + bd * queue.pop(0)
    return np.arange(len(ys)) * ts, np.array(ys)


@pytest.mark.parametrize("anti_windup", ANTI_WINDUP)
def test_the_exported_loop_on_the_plant_matches_the_time_responses(anti_windup):
    from pidpole_core import test_bench
    from pidpole_core.analysis.timeresp import responses

    # limits that bind: the set-point step's u reaches 0.8 and the load's -0.5
    g, gains, limits = test_bench()["G5"], (0.5, 0.3, 0.2), (-0.5, 0.8)
    ref = responses(g, gains, setpoint_weights=(1.0, 0.0), u_limits=limits,
                    anti_windup=anti_windup)  # fmt: skip
    assert ref.setpoint_u.max() == pytest.approx(0.8) and ref.disturbance_u.min() == -0.5
    errors = []
    for ts in (0.05, 0.01):  # the sampled loop converges to the continuous one
        pid = DiscretePid.design(gains, Ts=ts, Tf=ts, method="backward",
                                 setpoint_weights=(1.0, 0.0), u_limits=limits,
                                 anti_windup=anti_windup)  # fmt: skip
        t, y_load = _closed_loop(g, pid, ref.t[-1], 1.0, 0.0)
        t, y_sp = _closed_loop(g, pid, ref.t[-1], 0.0, 1.0)
        errors.append(max(np.max(np.abs(np.interp(ref.t, t, y_load) - ref.disturbance_y)),
                          np.max(np.abs(np.interp(ref.t, t, y_sp) - ref.setpoint_y))))  # fmt: skip
    assert errors[1] < 0.005 and errors[1] < errors[0] / 3, errors


def test_the_structured_texts_literals_are_iec_reals_and_comments_cannot_be_closed():
    import re

    from blark import parse_source_code

    # Ts = 1e-4 makes coefficients such as 5e-12, which IEC 61131-3 writes 5.0e-12
    pid = DiscretePid.design(GAINS, Ts=1e-4, N=10, u_limits=(0.0, 100.0))
    hostile = "G5 *) VAR_GLOBAL x : INT; END_VAR (*\n*/ int injected = 1; /*"
    code = export_code(pid, "st", plant=hostile, command="pidpole export --plant '*)'")
    assert parse_source_code(code).exception is None
    body = code[code.index("FUNCTION_BLOCK") :]
    assert "VAR_GLOBAL" not in body  # the plant's text stayed inside its comment
    literals = re.findall(r":=\s*(-?[0-9][0-9.eE+-]*);", body)
    assert literals and all(re.fullmatch(r"-?\d+\.\d+([eE][+-]?\d+)?", v) for v in literals)
    assert any("e-" in v for v in literals)
    for fmt in ("c", "python"):
        text = export_code(pid, fmt, plant=hostile)
        head = text.split("\n")
        assert sum("plant:" in ln for ln in head) == 1
        assert "*/ int injected" not in text and "\n*/" not in text
    namespace: dict = {}
    exec(compile(export_code(pid, "python", plant="a\nimport os; raise SystemExit"), "m", "exec"),
         namespace)  # fmt: skip
    assert "PidpolePid" in namespace


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")
def test_two_named_controllers_live_in_one_c_program(tmp_path):
    slow = DiscretePid.design((1.0, 0.2, 0.0), Ts=0.1)
    fast = DiscretePid.design((5.0, 2.0, 0.5), Ts=0.1, N=10)
    (tmp_path / "loop1.h").write_text(export_code(slow, "c", name="loop1"), encoding="utf-8")
    (tmp_path / "loop2.h").write_text(export_code(fast, "c", name="loop2"), encoding="utf-8")
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "loop1.h"\n#include "loop2.h"\n#include "loop1.h"\n'
        "int main(void) {\n    loop1 a;\n    loop2 b;\n    int k;\n"
        "    loop1_init(&a);\n    loop2_init(&b);\n"
        '    for (k = 0; k < 50; k++) printf("%.17g %.17g\\n", loop1_step(&a, 1.0, 0.1 * k),'
        " loop2_step(&b, 1.0, 0.1 * k));\n    return 0;\n}\n",
        encoding="utf-8",
    )
    exe = _compile(tmp_path / "main.c", "-Wfloat-equal", "-lm")
    out = np.array(subprocess.run([str(exe)], capture_output=True, text=True, check=True)
                   .stdout.split(), dtype=float).reshape(-1, 2)  # fmt: skip
    y = 0.1 * np.arange(50)
    np.testing.assert_allclose(out[:, 0], slow.simulate(np.ones(50), y), rtol=1e-12)
    np.testing.assert_allclose(out[:, 1], fast.simulate(np.ones(50), y), rtol=1e-12)
    assert "FUNCTION_BLOCK LOOP2" in export_code(fast, "st", name="loop2")
    assert "class Loop2:" in export_code(fast, "python", name="loop2")
    with pytest.raises(ValueError, match="name"):
        export_code(fast, "c", name="2loop")


def test_the_tracking_time_default_holds_for_any_gains_and_a_diverging_one_is_refused():
    # a pure I controller (Kp = 0) and a negative Kp (a design's complex controller) export
    for gains in ((0.0, 0.5, 0.0), (-0.23, -0.1, -0.4)):
        pid = DiscretePid.design(gains, Ts=0.1, Tf=0.05, u_limits=(-1.0, 1.0))
        assert pid.Tt >= pid.Ts and pid.warnings == []
        for fmt_ in ("c", "st", "python"):  # Kp = 0 has no standard form: said, no error
            assert "pidpole PID controller" in export_code(pid, fmt_)
    assert "standard: none" in export_code(DiscretePid.design((0.0, 0.5, 0.0), Ts=0.1), "c")
    # I += (Ts/Tt)(u - v) while saturated: a factor 1 - Ts/Tt per sample, so Ts/Tt < 2
    with pytest.raises(ValueError, match="tracking_time"):
        DiscretePid.design((2.0, 4.0, 0.0), Ts=0.1, u_limits=(-1.0, 1.0), tracking_time=0.05)
    ringing = DiscretePid.design((2.0, 4.0, 0.0), Ts=0.1, u_limits=(-1.0, 1.0),
                                 tracking_time=0.08)  # fmt: skip
    assert ringing.warnings and "alternates" in ringing.warnings[0]
    assert "warning: tracking time" in export_code(ringing, "c")
    r, y = _signals(3000)
    assert np.all(np.isfinite(ringing.simulate(r, y)))
    with pytest.raises(ValueError, match="setpoint_weights"):
        DiscretePid.design(GAINS, Ts=0.1, setpoint_weights=(float("nan"), 1.0))


def test_a_pi_by_tustin_exports_without_a_false_warning_and_the_header_states_units(tmp_path):
    out = run("export", "--gains", "1", "0.5", "0", "--ts", "0.1", "--units", "min",
              "--proportional-band")  # fmt: skip
    assert out.returncode == 0 and "warning" not in out.stderr, out.stderr
    assert "Ti = 0.03333333333333333 min" in out.stdout and "PB = 100.0 %" in out.stdout
    assert_usage_error(run("export", "--gains", "1", "0.5", "0", "--ts", "0.1",
                           "--setpoint-weights", "nan", "1"), "--setpoint-weights")  # fmt: skip
    assert_usage_error(run("export", "--gains", "1", "0.5", "0", "--ts", "0.1", "--name", "a-b"),
                       "--name")  # fmt: skip


def test_a_certified_controller_and_its_model_end_in_code(tmp_path):
    cert = tmp_path / "cert.json"
    made = run("certify", "--plant", "G5", "--K-range", "0.95", "1.05", "--samples", "5000",
               "--json")  # fmt: skip
    assert made.returncode == 0, made.stderr
    cert.write_text(made.stdout, encoding="utf-8")
    doc = json.loads(made.stdout)
    code = run("export", "--from-design", str(cert), "--ts", "0.1", "--filter-n", "10",
               "--format", "python")  # fmt: skip
    assert code.returncode == 0, code.stderr
    assert f"Kp = {doc['gains']['Kp']!r}" in code.stdout
    assert "plant: G5 (K 1, L 1, T 1, zeta 1)" in code.stdout
    model = tmp_path / "model.json"
    model.write_text(json.dumps({"plant": {"name": "TIC-101", "K": 2.0, "L": 0.5, "T": 3.0,
                                           "zeta": 1.2}}))  # fmt: skip
    named = run("export", "--from-design", str(cert), "--model", str(model), "--ts", "0.1")
    header = "plant: TIC-101 (K 2, L 0.5, T 3, zeta 1.2); designed for G5 (K 1, L 1, T 1, zeta 1)"
    assert header in named.stdout, named.stdout
    # a certificate with a filter: exported with that filter, another one refused
    made = run("certify", "--plant", "G5", "--K-range", "0.95", "1.05", "--samples", "5000",
               "--filter-n", "10", "--json")  # fmt: skip
    filtered = json.loads(made.stdout)
    cert.write_text(json.dumps(filtered), encoding="utf-8")
    tf = filtered["filter"]["Tf"]
    with_tf = run("export", "--from-design", str(cert), "--ts", "0.01")
    assert with_tf.returncode == 0 and f"Tf = {tf!r} s" in with_tf.stdout, with_tf.stdout[:600]
    assert_usage_error(run("export", "--from-design", str(cert), "--ts", "0.01", "--filter-n",
                           "5"), "the certificate holds with its filter")  # fmt: skip
    # a certification that failed exports with a warning, on stderr and in the code
    cert.write_text(json.dumps({**filtered, "certified": False}), encoding="utf-8")
    failed = run("export", "--from-design", str(cert), "--ts", "0.01", "--format", "st")
    assert (
        "NOT CERTIFIED" in failed.stderr
        and "warning: this controller is NOT CERTIFIED" in failed.stdout
    )


def test_manual_mode_survives_a_failed_reading_and_a_p_controller_gets_no_integral():
    pid = DiscretePid.design((1.0, 0.5, 0.0), Ts=0.1, u_limits=(0.0, 100.0))
    state = pid.initial_state()
    pid.step(state, 10.0, 0.0)
    # the operator's value is the command although the measurement failed; state kept
    assert [pid.step(state, 10.0, np.nan, True, v) for v in (20.0, 30.0, 140.0)] == [
        20.0, 30.0, 100.0]  # fmt: skip
    assert pid.step(state, 10.0, 0.0, True, np.nan) == 100.0  # a failed manual value holds
    # back to automatic at the first good reading, from the manual command: bumpless
    pid.step(state, 10.0, np.nan, True, 40.0)
    assert pid.step(state, 10.0, 2.0) == 40.0
    assert abs(pid.step(state, 10.0, 2.0) - 40.0) < 1.0  # then the loop goes on from there
    # back-calculation needs an integral: a P controller's saturation leaves nothing behind
    p = DiscretePid.design((2.0, 0.0, 0.0), Ts=0.1, u_limits=(-1.0, 1.0), tracking_time=1.0)
    st = p.initial_state()
    for _ in range(50):
        p.step(st, 5.0, 0.0)
    assert p.back_calculation == 0.0 and p.step(st, 0.0, 0.0) == 0.0


@pytest.mark.parametrize("name", ["none", "true", "int", "main", "if", "var", "a__b", "a_",
                                  "exp", "sqrtf", "LIMIT", "u", "_x", "x" * 33])  # fmt: skip
def test_a_name_that_is_no_identifier_everywhere_is_refused(name):
    with pytest.raises(ValueError, match="name"):
        export_code(DiscretePid.design(GAINS, Ts=0.1, N=8), "c", name=name)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")
def test_a_plant_name_cannot_break_the_code(tmp_path):
    pid = DiscretePid.design(GAINS, Ts=0.1, N=8)
    plant = "reactor coding: nope ??/ */ *) (*\n#include <nothing.h>"
    namespace: dict = {}
    exec(compile(export_code(pid, "python", plant=plant), "m.py", "exec"), namespace)
    path = tmp_path / "m.py"
    path.write_text(export_code(pid, "python", plant=plant), encoding="utf-8")
    ran = subprocess.run([sys.executable, str(path)], capture_output=True, text=True)
    assert ran.returncode == 0, ran.stderr  # the file's own coding line is never the plant's
    (tmp_path / "h.h").write_text(export_code(pid, "c", plant=plant), encoding="utf-8")
    (tmp_path / "m.c").write_text('#include "h.h"\nint main(void) { return 0; }\n')
    _compile(tmp_path / "m.c")


def _crossover(plant, gains, tf):
    """The gain crossover and phase margin of the filtered PID on ``plant`` by python-control,
    the delay a Padé(10) approximant (an independent computation)."""
    import control

    kp, ki, kd = gains
    w0 = 1.0 / plant.T
    g = control.tf([plant.K], [1.0, 2 * plant.zeta * w0, w0 * w0])
    delay = control.tf(*control.pade(plant.L, 10))
    c = control.tf([kp], [1.0]) + control.tf([ki], [1.0, 0.0]) + control.tf([kd, 0.0], [tf, 1.0])
    _, pm, _, wgc = control.margin(c * g * delay)
    return wgc, pm


def test_a_sample_time_slow_for_the_loop_is_warned_of():
    # the hold and the computation delay the output by about Ts/2: wgc Ts/2 of phase lost at
    # the crossover; warned of (stderr and the code's header) above a third of the margin
    from pidpole_core import test_bench

    gains = (1.0, 0.5, 0.5)
    wgc, pm = _crossover(test_bench()["G5"], gains, 0.5 / 1.0 / 10)
    base = ["export", "--gains", *map(str, gains), "--plant", "G5", "--filter-n", "10"]
    fast = run(*base, "--ts", "0.05")
    assert fast.returncode == 0 and "sampling every" not in fast.stderr
    ts = 3 * pm / math.degrees(wgc)  # loses pm/1.5 at the crossover
    slow = run(*base, "--ts", f"{ts:.6g}", "--format", "st")
    assert slow.returncode == 0
    said = [line for line in slow.stderr.splitlines() if "sampling every" in line]
    assert len(said) == 1 and f"({wgc:.3g} rad/s;" in said[0]
    assert f"costs about {math.degrees(wgc * ts / 2):.0f} deg" in said[0]
    assert f"of its {pm:.0f} deg margin" in said[0]
    assert "(* warning: sampling every" in slow.stdout
