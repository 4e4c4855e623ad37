"""docker-compose.yml: valid against the Compose specification, in step with the settings.
(No Docker engine runs here; the file is checked, not started.)"""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import yaml

from pidpole.services.settings import Settings

ROOT = Path(__file__).resolve().parents[2]


def test_compose_file_validates_against_the_compose_specification():
    exe = shutil.which("check-jsonschema") or str(
        Path(sys.executable).with_name("check-jsonschema")
    )
    out = subprocess.run(
        [exe, "--builtin-schema", "vendor.compose-spec", str(ROOT / "docker-compose.yml")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stdout + out.stderr


def test_compose_environment_is_in_step_with_the_settings():
    doc = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    fields = {f"PIDPOLE_{name.upper()}" for name in Settings.model_fields}
    services = doc["services"]
    for name in ("migrate", "api", "worker-sampling", "worker-reduce"):
        env = services[name]["environment"]
        unknown = {k for k in env if k.startswith("PIDPOLE_")} - fields
        assert not unknown, (name, unknown)
        assert env["PIDPOLE_DATABASE_URL"].startswith("postgresql://")
        assert env["PIDPOLE_BROKER_URL"].startswith("redis://")
    # the workers listen to the queues the settings name, and the API waits for the migration
    assert "sampling" in services["worker-sampling"]["command"]
    assert "reduce" in services["worker-reduce"]["command"]
    assert services["api"]["depends_on"]["migrate"]["condition"] == "service_completed_successfully"
    dockerfile = (ROOT / "Dockerfile").read_text()
    for package in ("pidpole_core", "services", "api", "workers"):
        assert re.search(rf"COPY {package}\b", dockerfile), package


def test_compose_ships_redis_with_append_only_persistence():
    # issue 13: a broker restarted with --appendonly no lost every queued message
    command = yaml.safe_load((ROOT / "docker-compose.yml").read_text())["services"]["redis"][
        "command"
    ]
    assert command[command.index("--appendonly") + 1] == "yes"
    assert (
        "redisdata:/data"
        in yaml.safe_load((ROOT / "docker-compose.yml").read_text())["services"]["redis"]["volumes"]
    )
