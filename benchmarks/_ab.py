"""What the A/B benchmarks share: an older commit's package imported beside this checkout's.

:func:`import_base` exports ``--base-ref`` with ``git archive`` into a temporary folder
(kept per commit, so its numba cache is reused), renames its package to
``aiauv_gym_base`` (imports rewritten) and puts it and this checkout on ``sys.path``,
so both versions import into one process.
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def export_base(ref: str, dest: Path) -> None:
    """``git archive ref aiauv_gym`` into ``dest/aiauv_gym_base`` with imports renamed."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", ref, "aiauv_gym"], check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    (dest / "aiauv_gym").rename(dest / "aiauv_gym_base")
    pattern = re.compile(r"\baiauv_gym(?=[.\s:])")
    for path in (dest / "aiauv_gym_base").rglob("*.py"):
        text = path.read_text()
        text = text.replace("register_envs()\n", "")  # the ids belong to this checkout
        path.write_text(pattern.sub("aiauv_gym_base", text))


def import_base(ref: str) -> str:
    """Make ``aiauv_gym_base`` (``ref``'s package) and this checkout importable; the commit."""
    commit = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", ref],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    tmp = Path(tempfile.gettempdir()) / f"aiauv_base_{commit[:12]}"  # kept: numba cache
    if not (tmp / "aiauv_gym_base").is_dir():
        tmp.mkdir(parents=True, exist_ok=True)
        export_base(commit, tmp)
    sys.path.insert(0, str(tmp))
    sys.path.insert(0, str(ROOT))
    return commit
