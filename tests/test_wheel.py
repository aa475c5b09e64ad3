"""The package as users install it: a built wheel in a fresh venv (slow: 10-20 minutes)."""

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_in_a_fresh_venv_runs_the_console_scripts_and_rl_zoo(tmp_path):
    if shutil.which("unzip") is None:
        pytest.skip("scripts/check_wheel.sh lists the wheel with unzip")
    proc = subprocess.run(
        ["bash", str(ROOT / "scripts" / "check_wheel.sh"), str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "wheel check passed" in proc.stdout
