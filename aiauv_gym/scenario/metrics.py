"""Scenario metrics: the ``metrics.json`` contract other tools read.

Three distances are kept apart (all [m], at the last step of each segment):

* **tracking error** ``||p_e - p_d(t)||``: against the reference trajectory p_d(t)
  of the reference model (5.72), which is what the controller tracks (the task
  error y_1 of (5.34));
* **reference lag** ``||p_d(t) - p_set||``: how far the reference model itself still
  is from the raw set-point (a property of Omega, not of the controller);
* **set-point error** ``||p_e - p_set||``: the distance to the raw set-point, at most
  the sum of the two.

Per controller key (``"hierarchical"``, ``"n_task"``, ``"decoupled"``):

================================================  ============================================
key                                               meaning
================================================  ============================================
``min_barrier``                                   barrier name -> min h over the run (plus
                                                  ``"joint_limits"``, the min over joints)
``ee_tracking_error_end_of_segment``              per segment, ``||p_e - p_d||`` [m]
``ee_tracking_error_max_segment``                 per segment, max ``||p_e - p_d||`` [m]
``ee_attitude_tracking_error_end_of_segment``     per segment, ``||vec(q_d (x) q_e*)||``
``reference_lag_end_of_segment``                  per segment, ``||p_d - p_set||`` [m]
``ee_position_error_end_of_segment``              per segment, ``||p_e - p_set||`` [m]
``ee_attitude_error_end_of_segment``              per segment, ``||vec(q_set (x) q_e*)||``
``joint_angles_end_of_segment``                   per segment, theta at its last step [rad]
``base_position_end_of_segment``                  per segment, p_b at its last step [m]
``segment_reachable``                             per segment, False inside the obstacle /
                                                  out of reach
``segment_start_s``                               per segment, start time [s]
``ee_position_error_max_380_400``                 max ``||p_e - p_d||`` for t in [380, 400] s
                                                  [m] (the tracking error; also under
                                                  ``ee_tracking_error_max_380_400``)
``ee_setpoint_error_max_380_400``                 max ``||p_e - p_set||`` for t in [380, 400] s
``base_position_error_max_380_400``               max ``||p_b - p_b,set||`` for t in [380, 400]
``base_position_error_max_reachable``             max ``||p_b - p_b,set||`` over the reachable
                                                  segments [m]
``max_abs_thrust``, ``max_abs_torque``            max ``|u|`` of the thrusters [N] and of the
                                                  joint torques [N m]
``internal_force_max``                            max ``||N^T u||``, N the null space of B [N]
``rate_bound_active_fraction``                    fraction of steps with some ``|du|`` at the
                                                  rate bound
``input_box_active_fraction``                     fraction of steps with some input on its
                                                  box: ``|u| = u_max`` or ``|du| = du_max``
``allocation_error``                              decoupled controller only (else ``None``):
                                                  ``median``, ``p95``, ``max`` of
                                                  ``||B u - tau_cmd||`` [N, N m]
``allocation_saturated_fraction``                 decoupled controller only (else ``None``):
                                                  fraction of steps with a box bound active
                                                  at the allocated input
``solve_time_ms``                                 ``median``, ``p95``, ``max`` per control step,
                                                  all levels [ms]
``fallbacks``                                     rung -> number of steps that used it
``wall_time_s``                                   wall time of the control loop [s]
``compile_time_s``                                wall time of the set-up and a warm-up
                                                  step before the loop (numba compilation
                                                  on a fresh checkout) [s]
``realtime_factor``                               simulated time / ``wall_time_s``
``duration_s``, ``n_steps``, ``n_joints``         length of the run, vehicle size
``claims``                                        the headline claims, see :func:`claims`
================================================  ============================================

Windows that the run does not reach (a short ``--duration``) hold ``None``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from aiauv_gym.scenario.config import ScenarioConfig
from aiauv_gym.scenario.runner import ScenarioLog, attitude_error

#: Thresholds of the headline claims (:func:`claims`).
TRACKED_POSITION = 0.01  # [m] tracking error at the end of a reachable segment
TRACKED_ATTITUDE = 0.01  # [-] attitude tracking error there
STRICT_PRIORITY = 1e-3  # [m] hierarchical EE tracking error max in 380-400 s
COMPROMISE = 1e-2  # [m] N-task EE tracking error max in 380-400 s (more than)
BARRIER_TOL = 1e-6  # a barrier counts as kept when h >= -BARRIER_TOL


def _window_max(values: np.ndarray, t: np.ndarray, lo: float, hi: float) -> float | None:
    mask = (t >= lo - 1e-9) & (t <= hi + 1e-9)
    return float(values[mask].max()) if mask.any() and t[-1] >= hi - 1.0 else None


def compute_metrics(log: ScenarioLog, cfg: ScenarioConfig) -> dict[str, Any]:
    """Metrics of one run (see the module docstring)."""
    n_joints = (log.x.shape[1] - 13) // 2
    n_thr = log.u.shape[1] - n_joints
    pos_err = np.linalg.norm(log.ee_position - log.setpoint_position, axis=1)
    track_err = np.linalg.norm(log.ee_position - log.ref_position, axis=1)
    lag = np.linalg.norm(log.ref_position - log.setpoint_position, axis=1)
    att_err = attitude_error(log.setpoint_quaternion, log.ee_quaternion)
    att_track = attitude_error(log.ref_quaternion, log.ee_quaternion)
    base_err = np.linalg.norm(log.x[:, :3] - log.base_target, axis=1)
    mins = {name: float(log.barriers[:, i].min()) for i, name in enumerate(log.barrier_names)}
    joint_cols = [i for i, n in enumerate(log.barrier_names) if n.startswith("joint")]
    if joint_cols:
        mins["joint_limits"] = float(log.barriers[:, joint_cols].min())
    per_seg: dict[str, list] = {
        k: []
        for k in (
            "pos",
            "att",
            "trk",
            "trk_max",
            "att_trk",
            "lag",
            "reach",
            "start",
            "theta",
            "base",
        )
    }
    base_reach = 0.0
    for seg, spec in enumerate(cfg.segments):
        idx = np.flatnonzero(log.segment == seg)
        complete = idx.size > 0 and log.t[-1] + cfg.control_period >= cfg.segment_end(seg) - 1e-6
        last = idx[-1] if complete else None
        for key, values in (
            ("pos", pos_err),
            ("att", att_err),
            ("trk", track_err),
            ("att_trk", att_track),
            ("lag", lag),
        ):
            per_seg[key].append(None if last is None else float(values[last]))
        per_seg["trk_max"].append(float(track_err[idx].max()) if complete else None)
        per_seg["theta"].append(None if last is None else log.x[last, 7 : 7 + n_joints].tolist())
        per_seg["base"].append(None if last is None else log.x[last, :3].tolist())
        per_seg["reach"].append(bool(spec["reachable"]))
        per_seg["start"].append(float(spec["start"]))
        if spec["reachable"] and idx.size:
            base_reach = max(base_reach, float(base_err[idx].max()))
    ts_ms = log.solve_time_s * 1e3
    rungs, counts = np.unique(log.rung, return_counts=True)
    sim_time = float(log.t[-1] + cfg.control_period)
    du = np.abs(np.diff(log.u, axis=0))
    at_bound = du >= cfg.du_max - 1e-5  # the QP box sits BOX_MARGIN = 1e-6 inside
    active = float(np.mean(np.any(at_bound, axis=1))) if du.size else 0.0
    du_all = np.abs(np.diff(log.u, axis=0, prepend=np.zeros((1, log.u.shape[1]))))
    on_box = (du_all >= cfg.du_max - 1e-5) | (np.abs(log.u) >= cfg.u_max - 1e-5)
    box_active = float(np.mean(np.any(on_box, axis=1)))
    alloc = log.allocation_error
    track_380 = _window_max(track_err, log.t, 380.0, 400.0)
    m: dict[str, Any] = {
        "min_barrier": mins,
        "ee_tracking_error_end_of_segment": per_seg["trk"],
        "ee_tracking_error_max_segment": per_seg["trk_max"],
        "ee_attitude_tracking_error_end_of_segment": per_seg["att_trk"],
        "reference_lag_end_of_segment": per_seg["lag"],
        "ee_position_error_end_of_segment": per_seg["pos"],
        "ee_attitude_error_end_of_segment": per_seg["att"],
        "joint_angles_end_of_segment": per_seg["theta"],
        "base_position_end_of_segment": per_seg["base"],
        "segment_reachable": per_seg["reach"],
        "segment_start_s": per_seg["start"],
        "ee_position_error_max_380_400": track_380,
        "ee_tracking_error_max_380_400": track_380,
        "ee_setpoint_error_max_380_400": _window_max(pos_err, log.t, 380.0, 400.0),
        "base_position_error_max_380_400": _window_max(base_err, log.t, 380.0, 400.0),
        "base_position_error_max_reachable": base_reach,
        "max_abs_thrust": float(np.abs(log.u[:, :n_thr]).max()) if n_thr else 0.0,
        "max_abs_torque": float(np.abs(log.u[:, n_thr:]).max()),
        "internal_force_max": float(log.internal_force.max()),
        "rate_bound_active_fraction": active,
        "input_box_active_fraction": box_active,
        "allocation_error": None
        if alloc.size == 0
        else {
            "median": float(np.median(alloc)),
            "p95": float(np.percentile(alloc, 95)),
            "max": float(alloc.max()),
        },
        "allocation_saturated_fraction": None
        if log.allocation_saturated.size == 0
        else float(np.mean(log.allocation_saturated)),
        "solve_time_ms": {
            "median": float(np.median(ts_ms)),
            "p95": float(np.percentile(ts_ms, 95)),
            "max": float(ts_ms.max()),
        },
        "fallbacks": {str(int(r)): int(c) for r, c in zip(rungs, counts, strict=True)},
        "wall_time_s": float(log.wall_time_s),
        "compile_time_s": float(log.compile_time_s),
        "realtime_factor": sim_time / max(log.wall_time_s, 1e-9),
        "duration_s": sim_time,
        "n_steps": int(log.t.size),
        "n_joints": n_joints,
    }
    m["claims"] = claims(m, log.controller)
    return m


def claims(m: dict[str, Any], controller: str) -> dict[str, bool | None]:
    """The headline claims of the scenario for one run's metrics.

    * ``barriers_kept``: every barrier h >= -1e-6 over the whole run;
    * ``reachable_tracked``: at the end of every reachable segment the end-effector is
      within 1 cm of p_d(t) and within 0.01 in attitude of q_d(t);
    * ``no_fallback``: no step used the fallback ladder;
    * ``priority_380_400``: hierarchical (and the decoupled baseline, whose kinematic
      layer has the same strict priority) — EE tracking error < 1 mm in 380-400 s;
      N-task — more than 1 cm there (the soft-priority compromise).

    A claim whose window the run does not reach is ``None``.
    """
    reach = m["segment_reachable"]
    trk = [e for e, r in zip(m["ee_tracking_error_end_of_segment"], reach, strict=True) if r]
    att = [
        e for e, r in zip(m["ee_attitude_tracking_error_end_of_segment"], reach, strict=True) if r
    ]
    done = [e for e in trk + att if e is not None]
    tracked = None
    if done:
        tracked = all(e < TRACKED_POSITION for e in trk if e is not None) and all(
            e < TRACKED_ATTITUDE for e in att if e is not None
        )
    e380 = m["ee_position_error_max_380_400"]
    if e380 is None:
        priority = None
    elif controller == "n_task":
        priority = e380 > COMPROMISE
    else:
        priority = e380 < STRICT_PRIORITY
    return {
        "barriers_kept": min(m["min_barrier"].values()) >= -BARRIER_TOL,
        "reachable_tracked": tracked,
        "no_fallback": all(k == "0" for k in m["fallbacks"]),
        "priority_380_400": priority,
    }
