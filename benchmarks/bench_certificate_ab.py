"""Side-by-side speed of the certificate's calls: this checkout against an older commit.

Run: ``python benchmarks/bench_certificate_ab.py --base-ref e5947f8 [--rounds 12]``
from a git checkout. Exports ``--base-ref`` as ``aiauv_gym_base`` (as
``bench_env_ab.py`` does, numba cache kept per commit), builds the same Reach env
(inputs mode, seed 1) in both versions, and times ``BackupCertifier.certify``,
``predict`` and ``brake`` on 50 fixed small random inputs at the start state, and the
compiled ``brake_input`` kernel alone, in interleaved rounds; prints the medians and
the median of the per-round ratios, and checks that both versions' certificate plans
are equal bit for bit.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _ab import import_base  # noqa: E402

from aiauv_gym.cli_types import DefaultsHelpFormatter, positive_int


def _time(f, reps: int) -> float:
    t = time.perf_counter()
    for _ in range(reps):
        f()
    return (time.perf_counter() - t) / reps * 1e6


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    p.add_argument("--base-ref", default="main", help="git commit or branch to compare with")
    p.add_argument("--rounds", type=positive_int, default=12, help="interleaved rounds")
    args = p.parse_args()
    commit = import_base(args.base_ref)
    versions = {}
    for tag, pkg in (("base", "aiauv_gym_base"), ("new", "aiauv_gym")):
        reach = importlib.import_module(f"{pkg}.envs.reach")
        cert = importlib.import_module(f"{pkg}.wrappers.certificate")
        env = reach.AIAUVReachEnv(action_mode="inputs")
        env.reset(seed=1)
        versions[tag] = (env, cert.BackupCertifier(env), cert.brake_input)
    rng = np.random.default_rng(0)
    x = versions["new"][0].state
    us = [np.clip(rng.normal(0.0, 3.0, 15), -5.0, 5.0) for _ in range(50)]
    same = all(
        np.array_equal(
            versions["base"][1].certify(x, u).plan, versions["new"][1].certify(x, u).plan
        )
        for u in us
    )
    calls = {}
    for tag, (env, cert, kernel) in versions.items():
        pk = env.model._pk
        calls[tag] = {
            "certify": lambda c=cert: [c.certify(x, u) for u in us],
            "predict": lambda c=cert: [c.predict(x, u) for u in us],
            "brake": lambda c=cert: [c.brake(x, u) for u in us],
            "brake_input kernel": lambda k=kernel, pk=pk: k(x, pk, 8.0, us[0], 5.0, 50.0),
        }
    reps = {"certify": 1, "predict": 1, "brake": 4, "brake_input kernel": 200}
    per = {"certify": len(us), "predict": len(us), "brake": len(us), "brake_input kernel": 1}
    res = {tag: {k: [] for k in reps} for tag in versions}
    for r in range(args.rounds):
        for tag in ("base", "new") if r % 2 else ("new", "base"):
            for name, f in calls[tag].items():
                res[tag][name].append(_time(f, reps[name]) / per[name])
    print(f"base: {args.base_ref} ({commit[:7]}), {args.rounds} interleaved rounds")
    print(f"certificate plans equal bit for bit: {same}\n")
    print("| call | base [us] | new [us] | median ratio new / base |")
    print("|---|---|---|---|")
    for name in reps:
        b, n = np.array(res["base"][name][1:]), np.array(res["new"][name][1:])
        print(f"| {name} | {np.median(b):.1f} | {np.median(n):.1f} | {np.median(n / b):.3f} |")


if __name__ == "__main__":
    main()
