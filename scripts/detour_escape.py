"""Does exploration noise get a stalled detour policy out of the dimple? White vs correlated.

    python scripts/detour_escape.py runs/detour_path_1m_s0 --episodes 20 --trials 12

The mechanism behind section 5b of ``docs/results.md``: a trained policy on
``AIAUVReachAround-v1`` that ends in front of the wall sits at the dimple where the
balls meet, its set-point on the leash ahead of the end effector, the QP's barriers
holding it there; small changes of the action change nothing, so the policy gradient
has nothing to follow. This script measures what exploration noise would find there.
For each evaluation episode (seeds ``--seed`` ...) that the deterministic policy ends
in front of the wall (a stall), it runs ``--trials`` continuations of ``--steps``
steps from its state after ``--warm`` steps with the policy's mean action plus noise
of std ``sigma`` per action entry (the actions clipped to the box), the noise

* held for ``k`` steps (``--holds``): drawn anew every k steps and held in between;
  ``k = 1`` is white noise (PPO's Gaussian exploration), larger k the temporally
  correlated exploration of gSDE (its noise is a function of the policy's features,
  held between samples of its exploration matrix, every ``sde_sample_freq`` steps),
  ``k = 0`` one draw held for the whole continuation,

and counts the continuations in which the end effector gets ``--off`` metres off
the start-to-target line (out of the dimple) and those in which it gets past the wall.
The noise draws are seeded (``--noise-seed``), so the table is reproducible;
``--json`` saves the numbers and ``--from-json FILE`` prints their table again.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from aiauv_gym.cli_types import (
    DefaultsHelpFormatter,
    nonnegative_int,
    positive_float,
    positive_int,
)
from baselines.detour import WallFrame
from baselines.rollouts import build_env, load_run


def noise_schedule(
    steps: int, hold: int, n: int, sigma: float, rng: np.random.Generator
) -> np.ndarray:
    """(steps, n) noise: N(0, sigma^2) draws, each held for ``hold`` steps (0: all of them)."""
    if hold < 0:
        raise ValueError(f"hold must be >= 0, got {hold}")
    every = steps if hold == 0 else hold
    draws = rng.normal(size=(-(-steps // every), n)) * sigma
    return np.repeat(draws, every, axis=0)[:steps]


class Stalls:
    """A trained run's policy on the detour's episodes, replayed to a stall and continued."""

    def __init__(self, run: Path) -> None:
        self.model, self.vecnorm, summary = load_run(run)
        self.env = build_env(summary["env_id"], summary["env_kwargs"], summary["filter"], 0.1, None)
        self.n_act = int(np.prod(self.env.action_space.shape))

    def _mean(self, obs: np.ndarray) -> np.ndarray:
        o = self.vecnorm.normalize_obs(obs[None]) if self.vecnorm is not None else obs[None]
        return self.model.predict(o, deterministic=True)[0][0]

    def _replay(self, seed: int, warm: int) -> tuple[np.ndarray, WallFrame] | None:
        """Reset with ``seed`` and run the mean policy ``warm`` steps (None: it ended)."""
        obs, _ = self.env.reset(seed=seed)
        frame = WallFrame(self.env)
        for _ in range(warm):
            obs, _, term, trunc, _ = self.env.step(self._mean(obs))
            if term or trunc:
                return None
        return obs, frame

    def stalled(self, seed: int, warm: int) -> bool:
        """Whether the mean policy's episode ends in front of the wall, there at ``warm`` too.

        The continuations start from the state after ``warm`` steps.
        """
        replay = self._replay(seed, warm)
        if replay is None or replay[1].where()[0] >= 0.0:
            return False
        obs, frame = replay
        while True:
            obs, _, term, trunc, info = self.env.step(self._mean(obs))
            if term or trunc:
                return frame.where()[0] < 0.0 and not info.get("is_success", False)

    def continuation(
        self, seed: int, warm: int, steps: int, sigma: float, hold: int, rng: np.random.Generator
    ) -> tuple[float, float]:
        """The farthest off the line [m] and along past the wall [m] in one continuation."""
        replay = self._replay(seed, warm)
        if replay is None:
            raise ValueError(f"episode {seed} ends within {warm} steps: no stall to continue")
        obs, frame = replay
        best_off, best_along = 0.0, -np.inf
        for noise in noise_schedule(steps, hold, self.n_act, sigma, rng):
            obs, _, term, trunc, _ = self.env.step(np.clip(self._mean(obs) + noise, -1.0, 1.0))
            along, off = frame.where()
            best_off, best_along = max(best_off, off), max(best_along, along)
            if term or trunc:
                break
        return best_off, best_along


def measure(
    run: Path,
    seeds: list[int],
    sigmas: list[float],
    holds: list[int],
    trials: int,
    warm: int,
    steps: int,
    off: float,
    noise_seed: int,
) -> dict:
    """Per (sigma, hold): continuations out of the dimple and past the wall, pooled."""
    stalls = Stalls(run)
    stalled = [s for s in seeds if stalls.stalled(s, warm)]
    rng = np.random.default_rng(noise_seed)
    rows = []
    for sigma in sigmas:
        for hold in holds:
            out = past = 0
            for seed in stalled:
                for _ in range(trials):
                    best_off, best_along = stalls.continuation(seed, warm, steps, sigma, hold, rng)
                    out += best_off > off
                    past += best_along > 0.0
            rows.append({"sigma": sigma, "hold": hold, "out": out, "past": past})
    return {
        "run": str(run),
        "seeds": seeds,
        "stalled_seeds": stalled,
        "holds": holds,
        "trials": trials,
        "warm": warm,
        "steps": steps,
        "off": off,
        "rows": rows,
    }


def _hold(hold: int, steps: int) -> str:
    """A hold length as the table names it."""
    return "1 (white)" if hold == 1 else f"{steps} (one draw)" if hold == 0 else str(hold)


def table(res: dict) -> str:
    """Markdown: escapes per noise size and kind."""
    n = len(res["stalled_seeds"]) * res["trials"]
    lines = [
        f"{len(res['stalled_seeds'])} of {len(res['seeds'])} episodes end in front of the "
        f"wall; from step {res['warm']}, {res['trials']} continuations each of {res['steps']} "
        f"steps ({n} per row)",
        "",
        "| noise std per action entry | noise held for [steps] | out of the dimple "
        f"(> {res['off']:.2f} m off the line) | past the wall |",
        "|---|---|---|---|",
    ]
    for r in res["rows"]:
        lines.append(
            f"| {r['sigma']:.2f} | {_hold(r['hold'], res['steps'])} "
            f"| {r['out']} of {n} ({r['out'] / max(n, 1):.0%}) "
            f"| {r['past']} of {n} ({r['past'] / max(n, 1):.0%}) |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Parse the arguments, measure, print the table."""
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    p.add_argument(
        "run", type=Path, nargs="?", help="a train.py output folder on AIAUVReachAround-v1"
    )
    p.add_argument(
        "--from-json", type=Path, help="instead of a run: print the table of a saved --json file"
    )
    p.add_argument("--episodes", type=positive_int, default=20, help="evaluation episodes")
    p.add_argument("--seed", type=int, default=100000, help="first episode seed")
    p.add_argument(
        "--sigmas", type=positive_float, nargs="+", default=[0.37, 1.0], help="noise stds"
    )
    p.add_argument(
        "--holds",
        type=nonnegative_int,
        nargs="+",
        default=[1, 8, 16, 32, 0],
        help="steps each noise draw is held (1: white; 0: the whole continuation)",
    )
    p.add_argument("--trials", type=positive_int, default=12, help="continuations per stall")
    p.add_argument("--warm", type=positive_int, default=150, help="mean-policy steps first")
    p.add_argument("--steps", type=positive_int, default=150, help="steps per continuation")
    p.add_argument("--off", type=positive_float, default=0.06, help="out of the dimple [m]")
    p.add_argument("--noise-seed", type=int, default=0, help="seed of the noise draws")
    p.add_argument("--json", type=Path, help="save the numbers here")
    args = p.parse_args(argv)
    if args.from_json is not None:
        if args.run is not None:
            p.error("give a run or --from-json, not both")
        if not args.from_json.is_file():
            p.error(f"{args.from_json}: no such file")
        print(table(json.loads(args.from_json.read_text())))
        return
    if args.run is None:
        p.error("give a run folder (or --from-json)")
    if not (args.run / "summary.json").is_file():
        p.error(f"{args.run} has no summary.json (not a train.py run folder)")
    summary = json.loads((args.run / "summary.json").read_text())
    if summary.get("env_id") != "aiauv_gym/AIAUVReachAround-v1":
        p.error(f"{args.run} was trained on {summary.get('env_id')}, not the detour task")
    seeds = list(range(args.seed, args.seed + args.episodes))
    res = measure(
        args.run,
        seeds,
        args.sigmas,
        args.holds,
        args.trials,
        args.warm,
        args.steps,
        args.off,
        args.noise_seed,
    )
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
    print(table(res))


if __name__ == "__main__":
    main()
