"""scripts/safety_tables.py: the robust suite's README summary is computed from its rows."""

from __future__ import annotations

import json
import re
from pathlib import Path

from helpers import load_script

ROOT = Path(__file__).resolve().parents[1]


def _module():
    return load_script("safety_tables")


def _row(name, inside, low, viol, steps, non_nominal):
    return {
        "condition": name,
        "inside_bounds": inside,
        "min_barrier": low,
        "violations": viol,
        "steps": steps,
        "non_nominal_rate": non_nominal,
        "uncertified": 0,
    }


def test_robust_summary_groups_sums_and_weights_the_rows():
    mod = _module()
    data = {
        "seeds": 2,
        "steps": 80,
        "rows": [
            _row("still water", True, 0.03, 0, 640, 0.5),
            _row("current 0.3 m/s at 0 deg", True, 0.05, 1, 600, 1.0),
            _row("current 0.3 m/s at 45 deg", True, 0.02, 2, 200, 0.0),
            _row("noise x1, estimated state", True, float("inf"), 0, 0, 0.0),
            _row("current 0.5 m/s", False, -0.2, 7, 640, 1.0),
        ],
    }
    lines = mod.robust_summary_table(data).splitlines()
    rows = [line for line in lines if line.startswith("| ") and "---" not in line][1:]
    assert len(rows) == 4  # the two directions are one group
    cur = next(r for r in rows if r.startswith("| current 0.3 m/s, 8"))
    assert "+0.0200" in cur and "3 of 800" in cur
    assert "25 %" in cur  # passed: (0 * 600 + 1 * 200) / 800
    assert "no start certified" in next(r for r in rows if r.startswith("| noise x1"))
    outside = next(r for r in rows if r.startswith("| current 0.5"))
    assert "**no**" in outside and "7 of 640" in outside


def test_readme_robust_summary_is_the_committed_runs():
    """The README's robust table is what the script makes of docs/data/robust_suite.json."""
    mod = _module()
    data = json.loads((ROOT / "docs" / "data" / "robust_suite.json").read_text())
    readme = (ROOT / "README.md").read_text()
    block = re.search(
        r"<!-- robust-summary:begin -->\n(.*?)\n<!-- robust-summary:end -->", readme, re.S
    )
    assert block is not None
    assert block.group(1) == mod.robust_summary_table(data)
