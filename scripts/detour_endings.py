"""How a trained policy's detour episodes end: past the wall, stalled at it, or elsewhere.

    python scripts/detour_endings.py runs/detour/ppo_filter_s0 --episodes 20 --seed 100000

Runs the trained policy of a ``train.py`` run (deterministic, or with ``--stochastic``
sampled with its own exploration noise, seeded per episode; its frozen normaliser, in
its own safety setting) on ``AIAUVReachAround-v1``'s evaluation episodes and, per
episode, records where the end effector ends up relative to the wall: its coordinate
along the start-to-target line measured from the wall's plane (negative: in front of
the wall, where the CLF-CBF QP stalls; positive: past it), its distance from that
line, and the final distance to the target. Prints a markdown summary and, with
``--json``, saves the per-episode numbers; ``--from-json A.json B.json ...`` prints
the table of saved runs together (their episodes pooled) without running anything:

    python scripts/detour_endings.py --from-json docs/data/training/round7/*.endings.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from aiauv_gym.cli_types import DefaultsHelpFormatter, positive_int
from baselines.detour import WallFrame
from baselines.rollouts import build_env, load_run


def endings(run: Path, seeds: list[int], stochastic: bool = False) -> dict[str, list[float]]:
    """Per episode: success, final error [m], along-line and off-line position [m].

    ``stochastic``: actions sampled from the policy (torch seeded with the episode's
    seed; a gSDE policy's exploration matrix drawn once at the episode's start, as
    ``sde_sample_freq = -1`` draws it once per rollout in training).
    """
    import torch

    model, vecnorm, summary = load_run(run)
    env = build_env(summary["env_id"], summary["env_kwargs"], summary["filter"], 0.1, None)
    out: dict[str, list[float]] = {k: [] for k in ("success", "error", "along", "off")}
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        frame = WallFrame(env)
        if stochastic:
            torch.manual_seed(seed)
            if getattr(model, "use_sde", False):
                model.policy.reset_noise(1)
        while True:
            o = vecnorm.normalize_obs(obs[None]) if vecnorm is not None else obs[None]
            action = model.predict(o, deterministic=not stochastic)[0][0]
            obs, _, term, trunc, info = env.step(action)
            if term or trunc:
                break
        along, off = frame.where()
        out["success"].append(float(info["is_success"]))
        out["error"].append(float(np.linalg.norm(frame.end_effector() - frame.target)))
        out["along"].append(along)
        out["off"].append(off)
    return out


def table(res: dict[str, list[float]]) -> str:
    """Markdown: the episodes grouped by where they ended."""
    rows = []
    groups = {
        "reached the target": [i for i, s in enumerate(res["success"]) if s],
        "past the wall, not at the target": [
            i for i, s in enumerate(res["success"]) if not s and res["along"][i] > 0
        ],
        "in front of the wall": [
            i for i, s in enumerate(res["success"]) if not s and res["along"][i] <= 0
        ],
    }
    rows.append(
        "| ended | episodes | final distance to target [m] | along the line from the wall "
        "[m] | off the line [m] |"
    )
    rows.append("|---|---|---|---|---|")
    for name, idx in groups.items():
        if not idx:
            rows.append(f"| {name} | 0 | - | - | - |")
            continue

        def rng(key: str, ids: list[int] = idx) -> str:
            v = [res[key][i] for i in ids]
            return f"{min(v):.3f} to {max(v):.3f}"

        rows.append(f"| {name} | {len(idx)} | {rng('error')} | {rng('along')} | {rng('off')} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> None:
    """Parse the arguments, run the episodes, print the table."""
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    p.add_argument(
        "run", type=Path, nargs="?", help="a train.py output folder (summary.json, model.zip)"
    )
    p.add_argument(
        "--from-json",
        type=Path,
        nargs="+",
        help="instead of a run: saved per-episode files (--json) to pool into one table",
    )
    p.add_argument("--episodes", type=positive_int, default=20, help="episodes")
    p.add_argument("--seed", type=int, default=100000, help="first episode seed")
    p.add_argument(
        "--stochastic",
        action="store_true",
        help="sample the policy's actions (its exploration noise) instead of its mean",
    )
    p.add_argument("--json", type=Path, help="save the per-episode numbers here")
    args = p.parse_args(argv)
    if args.from_json:
        if args.run is not None:
            p.error("give a run or --from-json, not both")
        pooled: dict[str, list[float]] = {}
        for path in args.from_json:
            if not path.is_file():
                p.error(f"{path}: no such file")
            for key, values in json.loads(path.read_text()).items():
                pooled.setdefault(key, []).extend(values)
        print(table(pooled))
        return
    if args.run is None:
        p.error("give a run folder (or --from-json)")
    if not (args.run / "summary.json").is_file():
        p.error(f"{args.run} has no summary.json (not a train.py run folder)")
    res = endings(args.run, list(range(args.seed, args.seed + args.episodes)), args.stochastic)
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
    print(table(res))


if __name__ == "__main__":
    main()
