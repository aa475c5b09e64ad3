"""Milliseconds per ``rgb_array`` frame: this tree's renderer against a git commit's.

Both renderers draw the same states (a seeded inputs-mode Reach episode), interleaved
in blocks so machine load hits both alike; prints the median per frame and the ratio.
The base renderer is ``aiauv_gym/envs/rendering.py`` of ``--base-ref`` loaded with
``git show`` (default: the last commit that redrew the whole figure for each frame).

Run::

    python benchmarks/bench_render.py --frames 40 --blocks 5
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import aiauv_gym  # noqa: F401  (registers the ids)
from aiauv_gym.cli_types import DefaultsHelpFormatter, positive_int
from aiauv_gym.envs.rendering import Renderer

ROOT = Path(__file__).resolve().parents[1]
BASE_REF = "e5947f8"
"""The last commit whose renderer cleared and re-plotted both axes for every frame."""


def base_renderer(ref: str):
    """The ``Renderer`` class of ``aiauv_gym/envs/rendering.py`` at ``ref``."""
    text = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{ref}:aiauv_gym/envs/rendering.py"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    path = Path(tempfile.mkdtemp()) / "rendering_base.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("rendering_base", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.Renderer


def states(n: int) -> list[tuple]:
    """``n`` successive draw() arguments of a seeded episode."""
    env = gym.make("aiauv_gym/AIAUVReach-v1", action_mode="inputs")
    env.reset(seed=0)
    u, rng, out = env.unwrapped, np.random.default_rng(0), []
    for _ in range(n):
        env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        poses = u.model.link_poses(u._x[: u.model.n_config])
        out.append((poses, u._ctx.ee_position.copy(), u._target.position, u._obstacles, u._t))
    return out


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    p.add_argument("--frames", type=positive_int, default=40, help="frames per block")
    p.add_argument("--blocks", type=positive_int, default=5, help="interleaved blocks")
    p.add_argument("--base-ref", default=BASE_REF, help="git commit of the base renderer")
    args = p.parse_args()
    data = states(args.frames)
    renderers = {"base": base_renderer(args.base_ref)(), "this tree": Renderer()}
    for r in renderers.values():
        r.draw(*data[0])  # first frame: figure set-up, excluded
    times: dict[str, list[float]] = {name: [] for name in renderers}
    for _ in range(args.blocks):
        for name, r in renderers.items():
            for d in data:
                t0 = time.perf_counter()
                r.draw(*d)
                times[name].append(time.perf_counter() - t0)
    med = {name: 1000 * float(np.median(t)) for name, t in times.items()}
    print(f"{args.frames * args.blocks} frames each, python {sys.version.split()[0]}")
    print("| renderer | median ms/frame | 600-step video [s] |")
    print("|---|---|---|")
    for name, m in med.items():
        print(f"| {name} | {m:.1f} | {0.6 * m:.0f} |")
    print(f"ratio base / this tree: {med['base'] / med['this tree']:.1f}x")


if __name__ == "__main__":
    main()
