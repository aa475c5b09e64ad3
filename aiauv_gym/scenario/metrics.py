"""Scenario metrics: the ``metrics.json`` contract other tools read.

Per controller key (``"hierarchical"``, ``"n_task"``):

==========================================  ==============================================
key                                         meaning
==========================================  ==============================================
``min_barrier``                             barrier name -> min h over the run
                                            (plus ``"joint_limits"``, the min over joints)
``ee_position_error_end_of_segment``        per 50-s segment, ||p_e - p_set|| [m] at its
                                            last step (raw set-point, not the filtered one)
``ee_attitude_error_end_of_segment``        per segment, ||vec(q_set (x) q_e*)||
``segment_reachable``                       per segment, False inside the obstacle / out of
                                            reach
``segment_start_s``                         per segment, start time [s]
``ee_position_error_max_380_400``           max ||p_e - p_d|| for t in [380, 400] s [m]: the
                                            task error y_1 of (5.34), p_d the reference
                                            model's output (what the controller tracks)
``ee_setpoint_error_max_380_400``           max ||p_e - p_set|| for t in [380, 400] s [m]
``base_position_error_max_380_400``         max ||p_b - p_b,set|| for t in [380, 400] s [m]
``solve_time_ms``                           ``median``, ``p95``, ``max`` per control step,
                                            all levels [ms]
``fallbacks``                               rung -> number of steps that used it
``wall_time_s``                             wall time of the run [s]
``realtime_factor``                         simulated time / wall time
``duration_s``, ``n_steps``                 length of the run
==========================================  ==============================================

Windows that the run does not reach (a short ``--duration``) hold ``None``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from aiauv_gym.scenario.config import ScenarioConfig
from aiauv_gym.scenario.runner import ScenarioLog, attitude_error


def _window_max(values: np.ndarray, t: np.ndarray, lo: float, hi: float) -> float | None:
    mask = (t >= lo - 1e-9) & (t <= hi + 1e-9)
    return float(values[mask].max()) if mask.any() and t[-1] >= hi - 1.0 else None


def compute_metrics(log: ScenarioLog, cfg: ScenarioConfig) -> dict[str, Any]:
    """Metrics of one run (see the module docstring)."""
    n_joints = (log.x.shape[1] - 13) // 2
    pos_err = np.linalg.norm(log.ee_position - log.setpoint_position, axis=1)
    track_err = np.linalg.norm(log.ee_position - log.ref_position, axis=1)
    att_err = attitude_error(log.setpoint_quaternion, log.ee_quaternion)
    base_err = np.linalg.norm(log.x[:, :3] - log.base_target, axis=1)
    mins = {name: float(log.barriers[:, i].min()) for i, name in enumerate(log.barrier_names)}
    joint_cols = [i for i, n in enumerate(log.barrier_names) if n.startswith("joint")]
    if joint_cols:
        mins["joint_limits"] = float(log.barriers[:, joint_cols].min())
    end_pos, end_att, reach, starts = [], [], [], []
    for seg, spec in enumerate(cfg.segments):
        idx = np.flatnonzero(log.segment == seg)
        end = cfg.segments[seg + 1]["start"] if seg + 1 < len(cfg.segments) else cfg.duration
        complete = idx.size > 0 and log.t[-1] + cfg.control_period >= end - 1e-6
        end_pos.append(float(pos_err[idx[-1]]) if complete else None)
        end_att.append(float(att_err[idx[-1]]) if complete else None)
        reach.append(bool(spec["reachable"]))
        starts.append(float(spec["start"]))
    ts_ms = log.solve_time_s * 1e3
    rungs, counts = np.unique(log.rung, return_counts=True)
    sim_time = float(log.t[-1] + cfg.control_period)
    return {
        "min_barrier": mins,
        "ee_position_error_end_of_segment": end_pos,
        "ee_attitude_error_end_of_segment": end_att,
        "segment_reachable": reach,
        "segment_start_s": starts,
        "ee_position_error_max_380_400": _window_max(track_err, log.t, 380.0, 400.0),
        "ee_setpoint_error_max_380_400": _window_max(pos_err, log.t, 380.0, 400.0),
        "base_position_error_max_380_400": _window_max(base_err, log.t, 380.0, 400.0),
        "solve_time_ms": {
            "median": float(np.median(ts_ms)),
            "p95": float(np.percentile(ts_ms, 95)),
            "max": float(ts_ms.max()),
        },
        "fallbacks": {str(int(r)): int(c) for r, c in zip(rungs, counts, strict=True)},
        "wall_time_s": float(log.wall_time_s),
        "realtime_factor": sim_time / max(log.wall_time_s, 1e-9),
        "duration_s": sim_time,
        "n_steps": int(log.t.size),
        "n_joints": n_joints,
    }
