"""The `hexapod` command: one console script, a subcommand per service and tool."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from services.cli import COMMANDS
from services.topics import NODES, node_class
from shared.service import topic_help
from tests.conftest import ROOT

HEXAPOD = str(Path(sys.executable).with_name("hexapod"))
COMMAND_NAMES = {"vision", "planner", "gait", "dynamics-check", "servo-bridge", "sim", "dashboard",
                 "camera", "up", "router", "maestro-emulator", "bench", "certs", "topics", "teleop", "record",
                 "replay", "doctor", "health", "topic", "node", "param",
                 "control-study", "report", "courses", "sweep", "sim-compare"}


def test_every_spec_subcommand_is_registered():
    assert set(COMMANDS) == COMMAND_NAMES


def test_top_level_help_lists_every_command():
    out = subprocess.run([HEXAPOD, "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    for name in COMMAND_NAMES:
        assert f"  {name} " in out.stdout


def test_unknown_command_fails_with_usage():
    out = subprocess.run([HEXAPOD, "fly"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "unknown command 'fly'" in out.stderr


@pytest.mark.parametrize("name", sorted(COMMAND_NAMES))
def test_each_subcommand_explains_its_options(name):
    out = subprocess.run([HEXAPOD, name, "--help"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "usage:" in out.stdout and "--" in out.stdout
    service = name.replace("-", "_")
    if service in NODES:                  # a service's help ends with the keys its node declares
        help_keys = topic_help(node_class(service))
        assert out.stdout.rstrip().endswith(help_keys), out.stdout[-800:]


SERVICES = ["vision", "planner", "gait", "dynamics_check", "servo_bridge", "sim", "dashboard", "camera",
            "up", "router", "bench", "certs", "teleop", "record", "doctor"]


@pytest.mark.parametrize("module", SERVICES)
def test_each_service_runs_as_python_dash_m(module):
    out = subprocess.run([sys.executable, "-m", f"services.{module}", "--help"], capture_output=True,
                         text=True, timeout=120, cwd=ROOT, env=dict(os.environ))
    assert out.returncode == 0, out.stderr
    assert "usage:" in out.stdout


@pytest.mark.parametrize("module", ["services.gait", "services.planner", "services.dynamics_check"])
def test_a_missing_zenoh_config_is_one_line_naming_the_file_not_a_traceback(module, tmp_path):
    missing = tmp_path / "nope.json5"
    out = subprocess.run([sys.executable, "-m", module, "--zenoh-config", str(missing)],
                         capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("error: ") and str(missing) in last and "no such Zenoh config file" in last
