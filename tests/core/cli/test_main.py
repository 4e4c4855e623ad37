"""The ``pidpole`` command itself (:mod:`pidpole_core.cli`): help, errors, progress, inputs."""

import json

from ._run import run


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


def test_the_first_run_says_it_compiles_the_kernel_and_the_second_does_not(tmp_path):
    # issue 30: the first design after an installation compiles its kernels; it says so
    env = {"PIDPOLE_KERNEL_CACHE": str(tmp_path / "kernels"), "PIDPOLE_KERNEL": "auto"}
    args = ("design", "--plant", "G5", "--samples", "600000", "--no-progress", "--json")
    first = run(*args, env=env)
    assert first.returncode == 0, first.stderr
    assert "compiling the sampling kernel once" in first.stderr
    second = run(*args, env=env)
    assert "compiling" not in second.stderr
    assert json.loads(second.stdout)["counts"] == json.loads(first.stdout)["counts"]


def test_a_mistyped_command_or_flag_gets_a_suggestion():
    out = run("desgin", "--plant", "G5")
    assert out.returncode == 2 and "did you mean 'design'?" in out.stderr, out.stderr
    flag = run("design", "--plant", "G5", "--sampels", "10")
    assert flag.returncode == 2 and "did you mean --samples?" in flag.stderr, flag.stderr


def test_the_progress_of_a_design_to_a_target_names_the_filter(monkeypatch, capsys):
    from pidpole_core.cli import _output, main

    monkeypatch.setattr(_output.LineProgress.__init__, "__defaults__", (0.0, 0.0))  # no quiet time
    assert main(["design", "--plant", "G5", "--samples", "200000", "--max-ms", "1.6"]) == 0
    err = capsys.readouterr().err
    assert "pidpole: sampling + target filter: " in err, err
    assert main(["design", "--plant", "G5", "--samples", "200000"]) == 0
    err = capsys.readouterr().err
    assert "pidpole: sampling: " in err and "target filter" not in err


def test_a_reader_that_goes_away_gets_no_traceback():
    # `pidpole identify ... --json | head -c 1`: the pipe closes before the document is written
    import subprocess
    import sys
    from pathlib import Path

    log = Path(__file__).resolve().parents[3] / "docs" / "examples" / "steptest.csv"
    command = [sys.executable, "-m", "pidpole_core.cli", "identify", str(log), "--time", "time_s",
               "--input", "CV", "--output", "PV", "--json"]  # fmt: skip
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()
    assert proc.wait(120) == 1
    assert proc.stderr.read() == b""
