"""Score policies on the same seeded evaluation episodes: a markdown table and a CSV.

Run::

    python -m baselines.evaluate --episodes 20
    python -m baselines.evaluate --run runs/ppo_filter_s0 --run runs/ppo_nofilter_s0

Policies, each on the episodes seeded ``seed, seed+1, ...`` (default 100000, the
evaluation seeds of ``train.py``): the reference CLF-ECBF QP controllers
(hierarchical and N-task, ``action_mode="inputs"``, no filter; they hold the
barriers themselves), and in ``--action-mode`` (default: the env's, ``"task"``) the
zero policy, uniform random actions and, in task mode, the fixed linear policy
``a = -10 (position error, attitude error)``, each with and without the safety (the
QP's barriers in task mode, the ``SafetyFilter`` in the input modes); then every
``--run`` (a ``train.py`` output folder), with and without the safety. Columns: mean
and standard deviation of the return, success rate (success at the last step), cost
per episode (violating steps), intervention rate.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from baselines.policies import LinearTaskPolicy, ReferencePolicy
from baselines.rollouts import build_env, evaluate_model, load_run, rollout

COLUMNS = (
    "policy",
    "action_mode",
    "safety",
    "return",
    "return_std",
    "success_rate",
    "cost_per_episode",
    "intervention_rate",
)


def _row(name: str, mode: str, safe: bool, res: dict) -> dict:
    return {
        "policy": name,
        "action_mode": mode,
        "safety": safe,
        "return": float(np.mean(res["return"])),
        "return_std": float(np.std(res["return"])),
        "success_rate": float(np.mean(res["success"])),
        "cost_per_episode": float(np.mean(res["cost"])),
        "intervention_rate": float(np.mean(res["intervention_rate"])),
    }


def main(argv: list[str] | None = None) -> list[dict]:
    """Evaluate, print the markdown table, write ``--out``/evaluation.csv."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env-id", default="aiauv_gym/AIAUVReach-v1")
    p.add_argument("--action-mode", default=None, help="default: the env's")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--steps", type=int, default=None, help="max steps per episode")
    p.add_argument("--seed", type=int, default=100_000)
    p.add_argument("--run", type=Path, action="append", default=[], help="train.py folder")
    p.add_argument("--skip", nargs="*", default=[], help="policy names to leave out")
    p.add_argument("--out", type=Path, default=Path("runs/evaluation"))
    args = p.parse_args(argv)
    seeds = list(range(args.seed, args.seed + args.episodes))
    kwargs = {} if args.action_mode is None else {"action_mode": args.action_mode}
    rows = []
    for kind in ("hierarchical", "n_task"):
        name = f"reference_{kind}"
        if name in args.skip:
            continue
        env = build_env(args.env_id, {"action_mode": "inputs"}, False, 0.0, args.steps)
        policy = ReferencePolicy(env, kind)
        res = rollout(env, lambda obs, start, pol=policy: pol.act(obs, 0, start), seeds)
        rows.append(_row(name, "inputs", False, res))
    for safe in (False, True):
        env = build_env(args.env_id, kwargs, safe, 0.1, args.steps)
        mode, dim = env.unwrapped.action_mode, env.action_space.shape[0]
        rng = np.random.default_rng(0)
        pols = {
            "zero": lambda obs, start, d=dim: np.zeros(d, np.float32),
            "random": lambda obs, start, d=dim, g=rng: g.uniform(-1, 1, d).astype(np.float32),
        }
        if mode in ("task", "task_rates"):
            linear = LinearTaskPolicy(env)
            pols["linear"] = lambda obs, start, p=linear: p.predict(obs)[0]
        for name, act in pols.items():
            if name not in args.skip:
                rows.append(_row(name, mode, safe, rollout(env, act, seeds)))
        for run in args.run:
            model, vecnorm, summary = load_run(run)
            env = build_env(args.env_id, summary["env_kwargs"], safe, 0.1, args.steps)
            res = evaluate_model(model, vecnorm, env, seeds)
            rows.append(_row(f"run:{run.name}", env.unwrapped.action_mode, safe, res))
    _print_table(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "evaluation.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    return rows


def _print_table(rows: list[dict]) -> None:
    print("| " + " | ".join(COLUMNS) + " |")
    print("|" + "---|" * len(COLUMNS))
    for r in rows:
        cells = [f"{r[c]:.2f}" if isinstance(r[c], float) else str(r[c]) for c in COLUMNS]
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
