"""Sweep the scenario's deviations from the thesis numbers and print a markdown table.

Each row runs the full 400-s scenario with the packaged config plus the overrides
shown, so the choices in ``aiauv_gym/configs/thesis_scenario.json`` can be checked:

    python scripts/sweep_scenario.py            # 22 runs of ~10 s each
"""

from __future__ import annotations

import sys

import numpy as np

from aiauv_gym.scenario import ScenarioConfig, compute_metrics, run_scenario

THESIS = {
    "du_max": 0.1,
    "reference": {"damping": 1.0, "natural_frequency": 0.12},
    "clf_normalization": "none",
    "rate_penalty": 0.0,
    "barrier_tightening": 0.0,
    "preserve": "clf",
}
OURS = {"du_max": 0.1}
VARIANTS: list[tuple[str, str, dict]] = [
    ("thesis numbers literally (du_max 0.1)", "hierarchical", THESIS),
    *[
        (f"packaged config, du_max {du}", ctrl, {"du_max": du})
        for du in (0.05, 0.1, 0.25, 0.5, 1.0)
        for ctrl in ("hierarchical", "n_task")
    ],
    (
        "du_max 0.1, but Omega = 0.12",
        "hierarchical",
        {**OURS, "reference": {"damping": 1.0, "natural_frequency": 0.12}},
    ),
    ("du_max 0.1, but literal CLF rows", "hierarchical", {**OURS, "clf_normalization": "none"}),
    ("du_max 0.1, but no rate penalty", "hierarchical", {**OURS, "rate_penalty": 0.0}),
    *[
        ("packaged config, but no rate penalty", ctrl, {"rate_penalty": 0.0})
        for ctrl in ("hierarchical", "n_task")
    ],
    ("du_max 0.1, but no barrier tightening", "hierarchical", {**OURS, "barrier_tightening": 0.0}),
    *[
        (
            f"du_max {du}, but scalar carried CLF rows only",
            "hierarchical",
            {"du_max": du, "preserve": "clf"},
        )
        for du in (0.1, 0.25)
    ],
    *[
        (f"output rows with output_tol {tol:g}", "hierarchical", {"output_tol": tol})
        for tol in (0.0, 5e-4, 1e-3)
    ],
]


def _row(label: str, controller: str, overrides: dict) -> str:
    cfg = ScenarioConfig.load(**overrides)
    log = run_scenario(cfg, controller, progress=False)
    m = compute_metrics(log, cfg)
    reach = [
        e
        for e, r in zip(m["ee_position_error_end_of_segment"], m["segment_reachable"], strict=True)
        if r
    ]
    att = [
        e
        for e, r in zip(m["ee_attitude_error_end_of_segment"], m["segment_reachable"], strict=True)
        if r
    ]
    ok = sum(e < 0.01 for e in reach)
    fb = sum(v for k, v in m["fallbacks"].items() if k != "0")
    return (
        f"| {label} | {controller} | {1e3 * max(reach):.1f} | {ok}/{len(reach)} | "
        f"{max(att):.4f} | {min(m['min_barrier'].values()):+.4f} | {fb} | "
        f"{1e3 * m['ee_position_error_max_380_400']:.2f} | "
        f"{m['base_position_error_max_380_400']:.2f} | {m['wall_time_s']:.1f} |"
    )


def main() -> None:
    """Run every variant and print the table."""
    print(
        "| variant | controller | worst reachable EE error at segment end [mm] | "
        "segments < 1 cm | worst attitude error | min barrier | fallback steps | "
        "EE tracking error max 380-400 s [mm] | base error max 380-400 s [m] | wall [s] |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for label, controller, overrides in VARIANTS:
        print(_row(label, controller, overrides), flush=True)
    np.set_printoptions(precision=3)
    sys.stdout.flush()


if __name__ == "__main__":
    main()
