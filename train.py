"""Train PPO or SAC on an AIAUV env, with or without the CBF safety filter.

Examples::

    python train.py --quick                       # CI smoke test, PPO + filter, < 2 min
    python train.py --algo ppo --timesteps 200000 --seed 0 --filter
    python train.py --algo sac --no-filter --tensorboard

Writes to ``--out`` (default ``runs/<algo>_<filter|nofilter>_s<seed>``):
``episodes.csv`` (per training episode: return, cost, interventions, length),
``evaluations.npz`` (periodic evaluation), checkpoints, ``final_model.zip`` and,
with ``--tensorboard``, TensorBoard logs.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import time
from pathlib import Path

import gymnasium as gym
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv
from tqdm import tqdm

import aiauv_gym  # noqa: F401  (registers the ids)
from aiauv_gym.registration import register_envs
from aiauv_gym.wrappers import SafetyFilter

register_envs()


class TqdmBar(BaseCallback):
    """A tqdm progress bar over the training timesteps (SB3's own bar needs ``rich``)."""

    def __init__(self, total: int):
        super().__init__()
        self.total = total

    def _on_training_start(self) -> None:
        self.bar = tqdm(total=self.total, unit="step", dynamic_ncols=True)

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


class EpisodeCSV(BaseCallback):
    """Write one row per finished training episode: return, cost, interventions."""

    FIELDS = ("episode", "timestep", "return", "cost", "interventions", "length", "wall_s")

    def __init__(self, path: Path):
        super().__init__()
        self.path = path
        self._acc: list[dict[str, float]] = []
        self._episode = 0
        self._t0 = time.perf_counter()

    def _on_training_start(self) -> None:
        self._file = self.path.open("w", newline="")
        self._writer = csv.DictWriter(self._file, self.FIELDS)
        self._writer.writeheader()
        self._acc = [self._zero() for _ in range(self.training_env.num_envs)]

    @staticmethod
    def _zero() -> dict[str, float]:
        return {"return": 0.0, "cost": 0.0, "interventions": 0, "length": 0}

    def _on_step(self) -> bool:
        for i, (info, r, done) in enumerate(
            zip(self.locals["infos"], self.locals["rewards"], self.locals["dones"], strict=True)
        ):
            acc = self._acc[i]
            acc["return"] += float(r)
            acc["cost"] += float(info.get("cost", 0.0))
            acc["interventions"] += int(info.get("safety", {}).get("intervened", False))
            acc["length"] += 1
            if done:
                self._episode += 1
                self._writer.writerow(
                    {
                        "episode": self._episode,
                        "timestep": self.num_timesteps,
                        "wall_s": round(time.perf_counter() - self._t0, 2),
                        **acc,
                    }
                )
                self._file.flush()
                self._acc[i] = self._zero()
        return True

    def _on_training_end(self) -> None:
        self._file.close()


def make_env(env_id: str, use_filter: bool, max_steps: int | None):
    """Factory of a monitored (and optionally filtered) env."""

    def thunk():
        kwargs = {} if max_steps is None else {"max_episode_steps": max_steps}
        env = gym.make(env_id, **kwargs)
        if use_filter:
            env = SafetyFilter(env)
        return Monitor(env, info_keywords=("cost",))

    return thunk


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    p.add_argument("--env-id", default="aiauv_gym/AIAUVReach-v0")
    p.add_argument(
        "--filter",
        dest="filter",
        action="store_true",
        default=True,
        help="train under the safety filter (default)",
    )
    p.add_argument("--no-filter", dest="filter", action="store_false")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timesteps", type=int, default=200_000)
    p.add_argument("--n-envs", type=int, default=1)
    p.add_argument(
        "--episode-steps",
        type=int,
        default=None,
        help="override max_episode_steps (default: the registered 600)",
    )
    p.add_argument("--eval-freq", type=int, default=10_000)
    p.add_argument("--eval-episodes", type=int, default=3)
    p.add_argument("--checkpoint-freq", type=int, default=50_000)
    p.add_argument(
        "--tensorboard",
        action="store_true",
        help="write TensorBoard logs (needs the [tensorboard] extra)",
    )
    p.add_argument("--quick", action="store_true", help="tiny smoke run (< 2 min)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    if args.tensorboard and importlib.util.find_spec("tensorboard") is None:
        p.error("--tensorboard needs TensorBoard: pip install -e '.[tensorboard]'")
    if args.quick:
        args.timesteps, args.episode_steps = 1024, 64
        args.eval_freq, args.eval_episodes, args.checkpoint_freq = 256, 1, 256
    return args


def build_model(args: argparse.Namespace, env, out: Path):
    """The SB3 model for ``args.algo``."""
    tb = str(out / "tb") if args.tensorboard else None
    if args.algo == "ppo":
        n_steps = 128 if args.quick else 2048
        return PPO(
            "MlpPolicy",
            env,
            n_steps=n_steps,
            batch_size=64,
            seed=args.seed,
            tensorboard_log=tb,
            verbose=0,
        )
    return SAC(
        "MlpPolicy",
        env,
        learning_starts=100 if args.quick else 1000,
        seed=args.seed,
        tensorboard_log=tb,
        verbose=0,
    )


def main(argv: list[str] | None = None) -> Path:
    """Train and return the output folder."""
    args = parse_args(argv)
    tag = f"{args.algo}_{'filter' if args.filter else 'nofilter'}_s{args.seed}"
    out = args.out or Path("runs") / (tag + ("_quick" if args.quick else ""))
    out.mkdir(parents=True, exist_ok=True)
    factory = make_env(args.env_id, args.filter, args.episode_steps)
    env = DummyVecEnv([factory for _ in range(args.n_envs)])
    env.seed(args.seed)
    eval_env = DummyVecEnv([factory])
    eval_env.seed(args.seed + 10_000)
    model = build_model(args, env, out)
    callbacks = [
        EpisodeCSV(out / "episodes.csv"),
        EvalCallback(
            eval_env,
            n_eval_episodes=args.eval_episodes,
            eval_freq=args.eval_freq,
            log_path=str(out),
            best_model_save_path=str(out),
            verbose=0,
        ),
        CheckpointCallback(args.checkpoint_freq, str(out / "checkpoints"), name_prefix=tag),
    ]
    if not args.no_progress:
        callbacks.append(TqdmBar(args.timesteps))
    t0 = time.perf_counter()
    model.learn(args.timesteps, callback=callbacks)
    model.save(out / "final_model")
    print(f"trained {args.timesteps} steps in {time.perf_counter() - t0:.1f} s -> {out}")
    return out


if __name__ == "__main__":
    main()
