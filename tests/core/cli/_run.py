"""Running the installed ``pidpole`` command as users do (a subprocess)."""

import os
import shutil
import subprocess
import sys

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
