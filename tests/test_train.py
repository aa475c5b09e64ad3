import csv
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_train_quick_runs_end_to_end_with_filter(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "train.py"), "--quick", "--no-progress", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert rows and {"return", "cost", "interventions"} <= set(rows[0])
    assert (out / "final_model.zip").exists() and (out / "evaluations.npz").exists()
    assert any((out / "checkpoints").iterdir())
