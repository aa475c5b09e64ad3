"""Ensembles of perturbed starts: do the scenario's claims hold beyond one trajectory?

:func:`perturbed_configs` returns the packaged start plus ``n`` starts whose base
position is moved by up to ``+-position_scale`` (default 1 mm) per axis and whose
joint angles by up to ``+-theta_scale`` (default 1e-3 rad), uniformly and seeded.
:func:`run_ensemble` runs every controller from every start and
:func:`summarize` reports, per controller, the worst case and the spread (min, max)
of the headline numbers and whether each claim of
:func:`~aiauv_gym.scenario.metrics.claims` held in every run.

``python -m aiauv_gym.scenario --ensemble 8`` runs it after the main job and
writes ``ensemble.json``.
"""

from __future__ import annotations

import copy
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from aiauv_gym.errors import ConfigurationError
from aiauv_gym.scenario.config import ScenarioConfig
from aiauv_gym.scenario.metrics import compute_metrics
from aiauv_gym.scenario.runner import run_scenario

#: Headline numbers summarised over the ensemble: key -> which end is the worst.
HEADLINE = {
    "min_barrier": "min",
    "worst_reachable_tracking_error": "max",
    "worst_reachable_attitude_tracking_error": "max",
    "worst_reachable_setpoint_error": "max",
    "ee_position_error_max_380_400": "max",
    "base_position_error_max_380_400": "max",
    "base_position_error_max_reachable": "max",
    "max_abs_thrust": "max",
    "internal_force_max": "max",
    "rate_bound_active_fraction": "max",
    "fallback_steps": "max",
    "wall_time_s": "max",
}


def perturbed_configs(
    cfg: ScenarioConfig,
    n: int,
    seed: int = 0,
    position_scale: float = 1e-3,
    theta_scale: float = 1e-3,
) -> list[ScenarioConfig]:
    """The config itself and ``n`` copies with perturbed initial states.

    Raises:
        ConfigurationError: For a negative ``n`` or non-positive scales.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise ConfigurationError(f"ensemble size must be an integer >= 0, got {n!r}")
    if not (position_scale > 0 and theta_scale > 0):
        raise ConfigurationError("ensemble perturbation scales must be positive")
    rng = np.random.default_rng(seed)
    out = [cfg]
    for _ in range(n):
        c = copy.deepcopy(cfg)
        s = c.initial_state
        s["p"] = list(np.asarray(s["p"]) + rng.uniform(-position_scale, position_scale, 3))
        theta = np.asarray(s["theta"])
        s["theta"] = list(theta + rng.uniform(-theta_scale, theta_scale, theta.size))
        out.append(c)
    return out


def headline(m: dict[str, Any]) -> dict[str, float]:
    """The numbers of one run's metrics that :func:`summarize` aggregates."""
    reach = m["segment_reachable"]

    def worst(key: str) -> float:
        vals = [e for e, r in zip(m[key], reach, strict=True) if r and e is not None]
        return max(vals) if vals else float("nan")

    return {
        "min_barrier": min(m["min_barrier"].values()),
        "worst_reachable_tracking_error": worst("ee_tracking_error_end_of_segment"),
        "worst_reachable_attitude_tracking_error": worst(
            "ee_attitude_tracking_error_end_of_segment"
        ),
        "worst_reachable_setpoint_error": worst("ee_position_error_end_of_segment"),
        "ee_position_error_max_380_400": _nan(m["ee_position_error_max_380_400"]),
        "base_position_error_max_380_400": _nan(m["base_position_error_max_380_400"]),
        "base_position_error_max_reachable": m["base_position_error_max_reachable"],
        "max_abs_thrust": m["max_abs_thrust"],
        "internal_force_max": m["internal_force_max"],
        "rate_bound_active_fraction": m["rate_bound_active_fraction"],
        "fallback_steps": float(sum(v for k, v in m["fallbacks"].items() if k != "0")),
        "wall_time_s": m["wall_time_s"],
    }


def _nan(value: float | None) -> float:
    return float("nan") if value is None else float(value)


def _one(args: tuple[ScenarioConfig, str]) -> dict[str, Any]:
    cfg, controller = args
    return compute_metrics(run_scenario(cfg, controller, progress=False), cfg)


def run_ensemble(
    cfg: ScenarioConfig,
    controllers: list[str],
    n: int = 8,
    seed: int = 0,
    jobs: int = 1,
) -> dict[str, list[dict[str, Any]]]:
    """Metrics of every controller from the packaged start and ``n`` perturbed ones.

    Args:
        cfg: The scenario.
        controllers: Controller names.
        n: Number of perturbed starts (the unperturbed one is always run first).
        seed: Seed of the perturbations.
        jobs: Worker processes (1: run in this process).

    Returns:
        ``{controller: [metrics of start 0, start 1, ...]}``.
    """
    cfgs = perturbed_configs(cfg, n, seed)
    tasks = [(c, name) for name in controllers for c in cfgs]
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            results = list(pool.map(_one, tasks))
    else:
        results = [_one(t) for t in tasks]
    out: dict[str, list[dict[str, Any]]] = {name: [] for name in controllers}
    for (_, name), m in zip(tasks, results, strict=True):
        out[name].append(m)
    return out


def _pairwise(ms: list[dict[str, Any]], key: str) -> list[float | None]:
    """Per segment, the largest difference of ``key`` between any two runs (max norm)."""
    out: list[float | None] = []
    for seg in range(len(ms[0][key])):
        vals = [m[key][seg] for m in ms]
        if any(v is None for v in vals):
            out.append(None)
            continue
        arr = np.asarray(vals, dtype=float)
        out.append(float((arr.max(axis=0) - arr.min(axis=0)).max()))
    return out


def summarize(runs: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Worst case, spread and claims over the ensemble, per controller.

    ``spread`` holds ``[min, max]`` of every :data:`HEADLINE` number and, per
    segment, the largest difference between any two runs of the joint angles [rad]
    and of the base position [m] at the segment's end (how far the redundant
    self-motion depends on the start).
    """
    summary: dict[str, Any] = {}
    for name, ms in runs.items():
        rows = [headline(m) for m in ms]
        worst, spread = {}, {}
        for key, side in HEADLINE.items():
            vals = np.array([r[key] for r in rows], dtype=float)
            if np.all(np.isnan(vals)):  # a window the runs do not reach
                spread[key] = [float("nan"), float("nan")]
            else:
                spread[key] = [float(np.nanmin(vals)), float(np.nanmax(vals))]
            worst[key] = spread[key][0] if side == "min" else spread[key][1]
        claim_keys = ms[0]["claims"].keys()
        held = {
            k: all(bool(m["claims"][k]) for m in ms)
            if all(m["claims"][k] is not None for m in ms)
            else None
            for k in claim_keys
        }
        spread["joint_angles_end_of_segment"] = _pairwise(ms, "joint_angles_end_of_segment")
        spread["base_position_end_of_segment"] = _pairwise(ms, "base_position_end_of_segment")
        summary[name] = {
            "n_runs": len(ms),
            "worst": worst,
            "spread": spread,
            "claims_held_in_every_run": held,
            "runs": rows,
        }
    return summary
