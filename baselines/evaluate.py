"""Score policies on the same seeded evaluation episodes: a markdown table and a CSV.

Run (``aiauv-evaluate`` is the installed console script, ``python -m baselines.evaluate``
the same)::

    aiauv-evaluate --episodes 20
    aiauv-evaluate --run runs/ppo_filter_s0 --run runs/ppo_nofilter_s0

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

from aiauv_gym.cli_types import nonnegative_int, positive_int
from aiauv_gym.envs.actions import ACTION_MODES
from baselines._options import add_env_id, new_parser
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


POLICY_NAMES = ("reference_hierarchical", "reference_n_task", "zero", "random", "linear")
"""The built-in policies (``--skip`` names); runs are ``run:<folder name>``."""


def train_run(text: str) -> Path:
    """A ``train.py`` output folder (``argparse`` type) with ``summary.json`` and a model."""
    path = Path(text)
    missing = [f for f in ("summary.json", "model.zip") if not (path / f).is_file()]
    if missing:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a train.py output folder (no {', '.join(missing)})"
        )
    return path


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``aiauv-evaluate`` (every option with its help and default)."""
    p = new_parser("aiauv-evaluate", __doc__)
    add_env_id(p)
    p.add_argument(
        "--action-mode",
        choices=ACTION_MODES,
        default=None,
        help="action mode of the zero, random and linear policies (default: the env's)",
    )
    p.add_argument("--episodes", type=positive_int, default=20, help="episodes per policy")
    p.add_argument(
        "--steps",
        type=positive_int,
        default=None,
        help="max steps per episode (default: the registered 600)",
    )
    p.add_argument(
        "--seed",
        type=nonnegative_int,
        default=100_000,
        help="seed of the first episode (aiauv-train's evaluation seeds)",
    )
    p.add_argument(
        "--run",
        type=train_run,
        action="append",
        default=[],
        help="an aiauv-train output folder (repeatable)",
    )
    p.add_argument(
        "--skip",
        nargs="*",
        choices=POLICY_NAMES,
        default=[],
        help="built-in policies to leave out",
    )
    p.add_argument(
        "--out", type=Path, default=Path("runs/evaluation"), help="folder of evaluation.csv"
    )
    return p


def main(argv: list[str] | None = None) -> list[dict]:
    """Evaluate, print the markdown table, write ``--out``/evaluation.csv."""
    args = build_parser().parse_args(argv)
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


def cli() -> None:
    """The ``aiauv-evaluate`` console script: :func:`main` on ``sys.argv``, exit status 0."""
    main()


if __name__ == "__main__":
    cli()
