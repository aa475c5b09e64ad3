"""Sweep the scenario's design switches on ensembles of starts and print a markdown table.

Each row runs the full 400-s scenario with the packaged config (or the named
packaged config) plus the overrides shown, from the packaged start and ``--starts``
perturbed ones (base +-1 mm, joints +-1e-3 rad), and reports the worst case over
them, so every choice in ``docs/controller.md`` is measured on more than one
trajectory:

    python scripts/sweep_scenario.py --starts 2 --jobs 2        # 26 rows x 3 starts
    python scripts/sweep_scenario.py --only conditioning        # one group of rows

Columns: worst tracking error against p_d(t) at the end of a reachable segment
(the controller's own error), the number of (start, segment) pairs tracked within
1 cm, the worst EE tracking error in 380-400 s, the lowest barrier value, fallback
steps, the largest thrust, the largest internal force (the input's component in
the null space of B), the share of steps with the rate bound active, and the
largest wall time of one run.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from aiauv_gym.scenario import ScenarioConfig
from aiauv_gym.scenario.ensemble import headline, run_ensemble, summarize

JV_NONE = {
    "ee_position": "sqrt",
    "ee_attitude": "sqrt",
    "base_position": "sqrt",
    "joint_velocity": "none",
}
SMOOTH = {**JV_NONE, "ee_position": "smooth", "ee_attitude": "smooth", "base_position": "smooth"}
OLD_PACKAGED = {  # the packaged config before issue 9 (commit aff9288)
    "du_max": 0.25,
    "reference": {"damping": 1.0, "natural_frequency": 0.2},
    "conditioning": "none",
    "clf_normalization": "sqrt",
    "rate_penalty": 0.01,
}
BOTH = ("hierarchical", "n_task")

#: (group, label, config name or None, overrides, controllers)
VARIANTS: list[tuple[str, str, str | None, dict, tuple[str, ...]]] = [
    ("packaged", "packaged config", None, {}, BOTH),
    ("literal", "thesis-literal config", "thesis-literal", {}, BOTH),
    ("literal", "packaged before issue 9 (du_max 0.25, Omega 0.2)", None, OLD_PACKAGED, BOTH),
    (
        "literal",
        "packaged before issue 9, but du_max 0.1 and Omega 0.12",
        None,
        {**OLD_PACKAGED, "du_max": 0.1, "reference": {"damping": 1.0, "natural_frequency": 0.12}},
        BOTH,
    ),
    ("conditioning", "conditioning none", None, {"conditioning": "none"}, BOTH),
    (
        "conditioning",
        "conditioning internal_force",
        None,
        {"conditioning": "internal_force"},
        ("n_task",),
    ),
    ("conditioning", "conditioning ridge, kappa 1e-4", None, {"conditioning": "ridge"}, BOTH),
    (
        "conditioning",
        "conditioning jacobi, kappa 0.1",
        None,
        {"conditioning": "jacobi", "conditioning_kappa": 0.1},
        ("n_task",),
    ),
    *[
        (
            "conditioning",
            f"conditioning floor, kappa {k:g}",
            None,
            {"conditioning_kappa": k},
            BOTH,
        )
        for k in (1e-6, 1e-5, 1e-3)
    ],
    (
        "conditioning",
        "floor on every level (not only the last)",
        None,
        {"condition_levels": "all"},
        ("hierarchical",),
    ),
    (
        "normalization",
        "sqrt rows for the joint-velocity task too",
        None,
        {"clf_normalization": "sqrt"},
        BOTH,
    ),
    (
        "normalization",
        "smooth rows sqrt(V + 1e-6) for the tracking tasks",
        None,
        {"clf_normalization": SMOOTH},
        BOTH,
    ),
    (
        "normalization",
        "literal CLF rows for every task",
        None,
        {"clf_normalization": "none"},
        BOTH,
    ),
    *[
        ("rate_penalty", f"rate penalty {lam:g}", None, {"rate_penalty": lam}, BOTH)
        for lam in (0.01, 0.1)
    ],
    *[("du_max", f"du_max {du:g}", None, {"du_max": du}, BOTH) for du in (0.25,)],
    (
        "reference",
        "Omega 0.2",
        None,
        {"reference": {"damping": 1.0, "natural_frequency": 0.2}},
        BOTH,
    ),
    ("tightening", "no barrier tightening", None, {"barrier_tightening": 0.0}, BOTH),
    *[
        (
            "posture",
            f"posture task eps {e:g}, weight {w:g} (lowest level)",
            None,
            {"posture": {"epsilon": e, "weight": w}},
            BOTH,
        )
        for e, w in ((2.0, 1.0), (2.0, 0.1))
    ],
    (
        "preserve",
        "scalar carried CLF rows only (preserve clf)",
        None,
        {"preserve": "clf"},
        ("hierarchical",),
    ),
    (
        "preserve",
        "exact output rows (output_tol 0)",
        None,
        {"output_tol": 0.0},
        ("hierarchical",),
    ),
]

HEADER = (
    "| variant | controller | worst tracking error at segment end [mm] | "
    "tracked < 1 cm | worst EE tracking error 380-400 s [mm] | min barrier | "
    "fallback steps | max thrust [N] | max internal force [N] | rate bound active [%] | "
    "joint spread [rad] | base spread [m] | wall [s] |\n"
    "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
)


def row(label: str, controller: str, ms: list[dict]) -> str:
    """One table row from the metrics of an ensemble."""
    hs = [headline(m) for m in ms]
    tracked = total = 0
    for m in ms:
        for e, r in zip(m["ee_tracking_error_end_of_segment"], m["segment_reachable"], strict=True):
            if r:
                total += 1
                tracked += e < 0.01
    w = {k: [h[k] for h in hs] for k in hs[0]}
    spread = summarize({controller: ms})[controller]["spread"]
    joints = max((v for v in spread["joint_angles_end_of_segment"] if v is not None), default=0)
    base = max((v for v in spread["base_position_end_of_segment"] if v is not None), default=0)
    return (
        f"| {label} | {controller} | {1e3 * max(w['worst_reachable_tracking_error']):.1f} | "
        f"{tracked}/{total} | {1e3 * max(w['ee_position_error_max_380_400']):.2f} | "
        f"{min(w['min_barrier']):+.4f} | {max(w['fallback_steps']):.0f} | "
        f"{max(w['max_abs_thrust']):.1f} | {max(w['internal_force_max']):.2f} | "
        f"{100 * max(w['rate_bound_active_fraction']):.0f} | {joints:.3f} | {base:.3f} | "
        f"{max(w['wall_time_s']):.1f} |"
    )


def main(argv: list[str] | None = None) -> int:
    """Run the variants and print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--starts", type=int, default=2, help="perturbed starts per row (default 2)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--only", default=None, help="run one group: " + ", ".join(sorted({v[0] for v in VARIANTS}))
    )
    args = p.parse_args(argv)
    print(f"{args.starts + 1} runs per row (packaged start + {args.starts} perturbed), worst case")
    print(HEADER)
    for group, label, name, overrides, controllers in VARIANTS:
        if args.only and group != args.only:
            continue
        start = time.perf_counter()
        cfg = ScenarioConfig.load(name, **overrides)
        runs = run_ensemble(cfg, list(controllers), args.starts, args.seed, args.jobs)
        for controller in controllers:
            print(row(label, controller, runs[controller]), flush=True)
        print(f"<!-- {label}: {time.perf_counter() - start:.0f} s -->", file=sys.stderr)
    np.set_printoptions(precision=3)
    return 0


if __name__ == "__main__":
    sys.exit(main())
