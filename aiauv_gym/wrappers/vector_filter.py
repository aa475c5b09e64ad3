r"""The certified safety filter over the native vector env, batched.

:class:`VectorSafetyFilter` wraps an :class:`~aiauv_gym.envs.vector.AIAUVVectorEnv`
and makes, for every vehicle, the decision that a
:class:`~aiauv_gym.wrappers.SafetyFilter` around that vehicle's single env makes:
the same candidate ladder (nominal -> projection -> blend -> brake (or the
continuation of the plan certified one step earlier) -> brake certified without
margins -> uncertified brake), the same certificate (:mod:`aiauv_gym.wrappers.certificate`),
the same margin floor, the same applied inputs, candidates, sources and
``info["safety"]`` entries, bit for bit (``tests/test_vector_filter.py`` steps it
beside a ``SyncVectorEnv`` of ``SafetyFilter`` envs).

What is batched: the certificate. One compiled call
(:func:`~aiauv_gym.wrappers.certificate.rollout_batch`, ``numba.prange`` over the
vehicles, the certificate's own rollout core) certifies every vehicle's nominal
input and computes the brake of those that failed; the projection QP runs only for
the vehicles whose nominal input failed, batched too for the filter's default
configuration (rate-aware rows in one level, DAQP: context, rows and QP data in one
compiled call, DAQP's C API in a second, the acceptance and clip in a third,
:mod:`aiauv_gym.wrappers._projection_kernels`; ``batched_projection`` says whether
it applies, ``projection_paths`` counts the projections by path), otherwise the
single filter's own :meth:`SafetyFilter._project` per vehicle, and each later rung
is one more batched call for the vehicles still without a certified input. The env
then applies the chosen inputs in its own batched step (:meth:`AIAUVVectorEnv.step_inputs`).

Not supported (:class:`~aiauv_gym.errors.ConfigurationError`): ``robust`` (the robust
certificate's estimator is per vehicle and not batched: use ``SafetyFilter(robust=...)``
on single envs) and ``feedback="estimated"`` with observation noise (the filter
certifies the true state here). ``record_timing`` records the wall time of the whole
batched filter (the same value for every vehicle), not a per-vehicle time.

Example:
    >>> from aiauv_gym.envs.vector import make_vector_env
    >>> from aiauv_gym.wrappers import VectorSafetyFilter
    >>> envs = VectorSafetyFilter(make_vector_env("aiauv_gym/AIAUVReach-v1", 32,
    ...                                           action_mode="inputs"))
    >>> obs, infos = envs.reset(seed=0)
    >>> obs, rewards, term, trunc, infos = envs.step(envs.action_space.sample())
    >>> infos["safety"]["source"]  # (32,): "nominal", "projection", ...
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorWrapper
from numba import njit

from aiauv_gym.control.context import build_context
from aiauv_gym.control.daqp_c import Workspaces
from aiauv_gym.control.hierarchy import BOX_MARGIN, STATUS_HELD, STATUS_SOLVED
from aiauv_gym.control.qp import DEFAULT_BACKEND, FEASIBILITY_TOL
from aiauv_gym.envs import _vector_kernels as kern
from aiauv_gym.envs.vector import AIAUVVectorEnv
from aiauv_gym.errors import ConfigurationError
from aiauv_gym.wrappers import _projection_kernels as proj
from aiauv_gym.wrappers.certificate import (
    DEFAULT_BRAKE_RATE,
    DEFAULT_MAX_STEPS,
    DEFAULT_TAIL_FACTOR,
    barrier_values_batch,
    rollout_batch,
)
from aiauv_gym.wrappers.robust import RobustSpec
from aiauv_gym.wrappers.safety_filter import SOURCES, SafetyFilter

__all__ = ["VectorSafetyFilter"]

_SOURCES = np.array(SOURCES, dtype=object)


@njit(cache=True, nogil=True)
def _row_dots(a: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """``a[i] @ a[i]`` of every row, in numpy's order for rows of < 16 entries."""
    out = np.empty(a.shape[0])
    for i in range(a.shape[0]):
        out[i] = kern.dot_seq(a[i], a[i])
    return out


class VectorSafetyFilter(VectorWrapper):
    """N :class:`~aiauv_gym.wrappers.SafetyFilter` decisions per step, certified in batches.

    Args:
        env: The native vector env (``action_mode`` ``"inputs"`` or ``"input_rates"``).
        mode, weights, intervention_tol, backend, tightening, gains, barrier_model,
            poles, margins, brake_rate, tail_factor, max_rollout_steps,
            correction_penalty, record_timing: As :class:`SafetyFilter` (the same for
            every vehicle).
        robust: Must be False (not batched).

    Raises:
        ConfigurationError: For another env than an :class:`AIAUVVectorEnv`,
            ``robust``, ``feedback="estimated"`` with observation noise, and whatever
            :class:`SafetyFilter` raises for its options.
        InputShapeError, NonFiniteError: From :meth:`step`, for actions of a wrong
            shape or with NaN.
    """

    def __init__(
        self,
        env: AIAUVVectorEnv,
        mode: str = "single",
        weights: np.ndarray | None = None,
        intervention_tol: float = 1e-3,
        backend: str = DEFAULT_BACKEND,
        tightening: dict[str, float] | None = None,
        gains: tuple[float, float] = (3.0, 4.0),
        barrier_model: str = "rate_aware",
        poles: tuple[float, float, float] = (1.0, 2.0, 6.0),
        margins: dict[str, float] | None = None,
        brake_rate: float = DEFAULT_BRAKE_RATE,
        tail_factor: float = DEFAULT_TAIL_FACTOR,
        max_rollout_steps: int = DEFAULT_MAX_STEPS,
        correction_penalty: float = 0.0,
        record_timing: bool = False,
        robust: bool | RobustSpec = False,
    ) -> None:
        if not isinstance(env, AIAUVVectorEnv):
            raise ConfigurationError(
                "VectorSafetyFilter wraps the native AIAUVVectorEnv (aiauv_gym.make_vec or "
                f"make_vector_env), got {type(env).__name__}; for other vector envs wrap "
                "each single env in SafetyFilter"
            )
        if robust is not False and robust is not None:
            raise ConfigurationError(
                "VectorSafetyFilter does not batch the robust certificate (robust=...); use "
                "SafetyFilter(robust=...) on single envs (vectorization_mode='sync')"
            )
        if env.envs[0].action_mode not in ("inputs", "input_rates"):
            raise ConfigurationError(
                "VectorSafetyFilter filters input actions: make the vector env with "
                f"action_mode 'inputs' or 'input_rates', not {env.envs[0].action_mode!r}"
            )
        ocean = env.envs[0].ocean
        if ocean.feedback == "estimated" and ocean.noisy:
            raise ConfigurationError(
                "VectorSafetyFilter certifies the true state; feedback='estimated' with "
                "observation noise needs SafetyFilter on single envs"
            )
        super().__init__(env)
        options = {
            "mode": mode,
            "weights": weights,
            "intervention_tol": intervention_tol,
            "backend": backend,
            "tightening": tightening,
            "gains": gains,
            "barrier_model": barrier_model,
            "poles": poles,
            "margins": margins,
            "brake_rate": brake_rate,
            "tail_factor": tail_factor,
            "max_rollout_steps": max_rollout_steps,
            "correction_penalty": correction_penalty,
            "record_timing": record_timing,
        }
        # one single filter per vehicle: validates the options as SafetyFilter does and
        # holds that vehicle's projection (barriers, QP); its certifier the safe set
        self.filters = [SafetyFilter(single, **options) for single in env.envs]
        first = self.filters[0]
        cert = first.certifier
        self.intervention_tol = first.intervention_tol
        self.correction_penalty = first.correction_penalty
        self.record_timing = first.record_timing
        # writable copies: numba's parallel loops take no read-only arrays inside tuples
        dt, n_sub, method, pk, u_max, du_max = cert._plant_args
        self._pk = tuple(np.array(p) for p in pk)
        self._plant_args = (dt, n_sub, method, self._pk, u_max, du_max)
        for filt in self.filters[1:]:
            if any(
                a.tobytes() != b.tobytes()
                for a, b in zip(filt.certifier._pk, self._pk, strict=True)
            ):
                raise ConfigurationError("the vehicles' nominal models differ")
        self._backup = (cert.brake_rate, cert.tail_factor, cert.max_steps)
        self._u_max = first.plant.u_max
        ee_offset, centers, _, sigma_min, limits = cert._set_args
        self._ee_offset, self._sigma_min, self._limits = ee_offset, sigma_min, limits
        n, m, ns = env.num_envs, first.m, env._n_state
        s, nb, k = cert.max_steps, cert.margins.shape[0], centers.shape[0]
        self._k = k
        self._centers = np.zeros((n, k, 3))
        self._clearances = np.zeros((n, k))
        self._full = np.zeros((n, nb))
        self._floor = np.zeros((n, nb))
        self._floor_set = np.zeros(n, dtype=np.bool_)
        # rollout buffers, two per vehicle: slot cur[e] holds the last certified rollout
        # (the single certifier's _last_ok, for the continuation), the other the next
        self._plan = np.zeros((2, n, s, m))
        self._pmin = np.zeros((2, n, s))
        self._states = np.zeros((2, n, s, ns))
        self._cur = np.zeros(n, dtype=np.int64)
        self._ok_valid = np.zeros(n, dtype=np.bool_)
        self._ok_off = np.zeros(n, dtype=np.int64)
        self._ok_total = np.zeros(n, dtype=np.int64)
        self._ok_margins = np.zeros((n, nb))
        self._code = np.zeros(n, dtype=np.int64)
        self._lowest = np.zeros(n)
        self._steps = np.zeros(n, dtype=np.int64)
        self._brake = np.zeros((n, m))
        self._t = np.zeros(n)  # each vehicle's time since reset [s], summed as the env sums it
        self.last_filter_time_s = 0.0
        self._summary = {
            key: np.zeros(n, dtype=np.int64)
            for key in ("steps", "interventions", "violations", "uncertified", "rollouts")
        }
        self._rungs = np.zeros((n, len(SOURCES)), dtype=np.int64)
        self._min_h = np.full(n, np.inf)
        self._corr = np.zeros(n)
        self._setup_batched_projection()

    # ------------------------------------------------------------- reset
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset vehicles (as :meth:`AIAUVVectorEnv.reset`) and certify their start."""
        mask = np.ones(self.num_envs, dtype=np.bool_)
        if options is not None and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"]).copy()
        obs, infos = self.env.reset(seed=seed, options=options)
        self._on_reset(np.flatnonzero(mask))
        return obs, infos

    def _on_reset(self, idx: np.ndarray) -> None:
        """Each reset vehicle: safe set, floor, summary, and its start certified (brake)."""
        if idx.size == 0:
            return
        venv = self.env
        for e in idx:
            cert = self.filters[e].certifier
            cert.set_safe_set(venv.envs[e].safe_set)
            _, centers, clearances, _, _ = cert._set_args
            if centers.shape[0] != self._k:
                raise ConfigurationError(
                    f"VectorSafetyFilter needs {self._k} obstacles per episode, got "
                    f"{centers.shape[0]}"
                )
            self._centers[e] = centers
            self._clearances[e] = clearances
            self._full[e] = cert.margins
            self._brake[e] = cert.brake(venv._x[e], venv._u_prev[e])
        self._floor_set[idx] = False
        self._ok_valid[idx] = False
        self._t[idx] = 0.0
        for value in self._summary.values():
            value[idx] = 0
        self._rungs[idx] = 0
        self._min_h[idx] = np.inf
        self._corr[idx] = 0.0
        self._certify(idx, self._brake, self._full)
        for e in idx:
            if self._code[e] == 0:
                self._accept(int(e), self._full[e])
            else:
                reason = ("certified", "barrier", "horizon", "diverged")[self._code[e]]
                gym.logger.warn(
                    f"VectorSafetyFilter: vehicle {e}: the start state is not certified "
                    f"(brake rollout: {reason}); the guarantee starts at the first certified "
                    "step"
                )

    def _setup_batched_projection(self) -> None:
        """Buffers of the compiled projection (:mod:`._projection_kernels`), if it applies.

        It covers the filter's default configuration: rate-aware rows in one level of hard
        rows (``mode="single"``, or no obstacles), the DAQP backend, scalar input limits and
        one nominal model; otherwise every projection runs the single filter's own
        :meth:`SafetyFilter._project` (``batched_projection`` is False).
        """
        first = self.filters[0]
        model = self.env.envs[0].model
        ra = first._rate_aware
        same_model = all(
            a.tobytes() == b.tobytes() for a, b in zip(model.packed_params, self._pk, strict=True)
        ) and all(f.env.unwrapped.model.ee_offset == model.ee_offset for f in self.filters)
        self.batched_projection = bool(
            first.barrier_model == "rate_aware"
            and first.backend == "daqp"
            and (first.mode == "single" or self._k == 0)
            and np.ndim(first.plant.u_max) == 0
            and np.ndim(first.plant.du_max) == 0
            and same_model
            and ra.model.ee_offset == self._ee_offset
        )
        #: projections so far by path: solved or found infeasible in the compiled batch,
        #: or run by the single filter (not covered, or a Clarabel re-solve)
        self.projection_paths = {"compiled": 0, "compiled_infeasible": 0, "single_filter": 0}
        if not self.batched_projection:
            return
        # the actuation-index and joint-limit bounds (tightening folded in): the same for
        # every vehicle, from the first one's barriers; a vehicle whose differ takes the
        # single filter's projection
        plan = ra._compiled_plan(first.filter_barriers())
        if plan is None:
            self.batched_projection = False
            return
        self._qp_sigma_min = float(plan[2])
        self._qp_limits = np.array(plan[3], dtype=np.float64)
        n, m = self.num_envs, first.m
        rows = self._k + 1 + 2 * model.n_joints
        self._qp_ws = Workspaces(n, m, rows)
        self._qp_code = np.zeros(n, dtype=np.int64)
        self._qp_flags = np.zeros(n, dtype=np.int64)
        self._qp_lo = np.zeros((n, m))
        self._qp_hi = np.zeros((n, m))
        self._qp_out = np.zeros((n, m))
        self._qp_centers = np.zeros((n, self._k, 3))
        self._qp_clearances = np.zeros((n, self._k))
        self._qp_key: list[Any] = [None] * n
        self._qp_consts = (
            float(ra.eps), float(ra.dt), *ra.poles, np.ascontiguousarray(first.W),
            np.ascontiguousarray(-2.0 * first.W), float(first.plant.u_max),
            float(first.plant.du_max), BOX_MARGIN,
        )  # fmt: skip

    def _projection_plan(self, e: int) -> bool:
        """Refresh vehicle e's rows data from its filter's barriers; False if not covered."""
        filt = self.filters[e]
        barriers = filt.filter_barriers()
        plan = filt._rate_aware._compiled_plan(barriers)
        if plan is None:
            return False
        centers, clearances, sigma_min, limits = plan
        if self._qp_key[e] is not barriers:
            if (
                centers.shape[0] != self._k
                or sigma_min != self._qp_sigma_min
                or limits.tobytes() != self._qp_limits.tobytes()
            ):
                return False
            self._qp_centers[e] = centers
            self._qp_clearances[e] = clearances
            self._qp_key[e] = barriers
        return True

    def _project_batch(
        self, left: np.ndarray, u_rl: np.ndarray, x: np.ndarray, u_prev: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The projections of vehicles ``left``: ``(codes, projections)`` (rows as ``left``).

        Codes :data:`._projection_kernels.CODE_SOLVED` (the projection), ``CODE_HELD`` (none)
        or ``CODE_PYTHON`` (run :meth:`SafetyFilter._project` for it).
        """
        covered = np.array([self._projection_plan(int(e)) for e in left], dtype=np.bool_)
        group = np.ascontiguousarray(left[covered], dtype=np.int64)
        code = self._qp_code
        code[left] = proj.CODE_PYTHON
        if group.size:
            ws = self._qp_ws
            eps, dt, p1, p2, p3, W, m2W, u_max, du_max, margin = self._qp_consts
            proj.projection_qp_data(
                group, x, np.ascontiguousarray(u_rl, dtype=np.float64), u_prev, self._pk,
                self._ee_offset, self._qp_centers, self._qp_clearances, self._qp_sigma_min,
                self._qp_limits, eps, dt, p1, p2, p3, W, m2W, u_max, du_max, margin, ws.H,
                ws.f, ws.A, ws.bupper, ws.blower, self._qp_lo, self._qp_hi, code,
            )  # fmt: skip
            proj.projection_solve(
                group, code, ws.ready, ws.work, ws.problem, ws.result, ws.x, ws.lam,
                self._qp_flags,
            )  # fmt: skip
            proj.projection_accept(
                group, code, self._qp_flags, ws.x, ws.A, ws.bupper, ws.blower, self._qp_lo,
                self._qp_hi, FEASIBILITY_TOL, self._qp_out,
            )  # fmt: skip
        return code[left], self._qp_out[left]

    # -------------------------------------------------------------- step
    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Filter every vehicle's action, step them all, report in ``infos["safety"]``."""
        venv = self.env
        n = self.num_envs
        proposed = venv._check_actions(actions).copy()
        mode = venv.autoreset_mode
        if mode == AutoresetMode.DISABLED and venv._needs_reset.any():
            raise ConfigurationError(
                "autoreset_mode DISABLED: reset the ended vehicles "
                "(options={'reset_mask': ...}) before stepping them"
            )
        # NEXT_STEP: the vehicles that ended last step are reset instead of stepped
        active = ~venv._needs_reset if mode == AutoresetMode.NEXT_STEP else np.ones(n, np.bool_)
        start = time.perf_counter()
        u_cmd, u_rl = venv.scale_actions(proposed)
        d = self._filter(u_rl, np.flatnonzero(active))
        u_safe = d["applied_input"]
        self.last_filter_time_s = time.perf_counter() - start
        obs, rewards, terminated, truncated, infos = venv.step_inputs(proposed, u_safe)
        done = terminated | truncated
        self._t[active] += venv._dt
        u_max = self._u_max
        diff = u_safe - u_rl
        gap = np.sqrt(_row_dots(diff))
        safety: dict[str, Any] = {
            "proposed_action": proposed,
            "proposed_input": u_cmd,
            "nominal_input": u_rl,
            "applied_action": u_safe / u_max,
            **d,
            "intervened": np.max(np.abs(diff), axis=1) > self.intervention_tol * u_max,
            "correction_norm": gap,
            "relative_correction": gap / np.maximum(np.sqrt(_row_dots(u_rl)), u_max),
        }
        if self.record_timing:
            safety["filter_time_s"] = np.full(n, self.last_filter_time_s)
        final = mode == AutoresetMode.SAME_STEP and done.any()
        in_main = active & ~done if final else active
        step_part = (lambda key: _merge(infos, key, done)) if final else infos.__getitem__
        safety["barriers"] = step_part("barriers")
        safety["min_barrier"] = step_part("min_barrier")
        extra: dict[str, Any] = {"safety": safety}
        if self.correction_penalty > 0:
            scaled = diff / u_max
            term = -self.correction_penalty * _row_dots(scaled)
            rewards = np.where(active, rewards + term, rewards)
            extra["reward_terms"] = {"filter_correction": term}
            extra["reward_filter_correction"] = term
        self._update_summary(active, safety, step_part("cost"))
        ended = np.flatnonzero(active & done)
        _put(infos, extra, in_main)
        target = infos
        if final:
            target = infos["final_info"]
            _put(target, extra, active & done)
        for e in ended:
            venv._add_info(target, {"safety_episode": self.episode_summary(int(e))}, int(e))
        if mode == AutoresetMode.NEXT_STEP:
            self._on_reset(np.flatnonzero(~active))
        elif mode == AutoresetMode.SAME_STEP:
            self._on_reset(np.flatnonzero(done))
        return obs, rewards, terminated, truncated, infos

    # ------------------------------------------------------------ filter
    def _certify(self, idx: np.ndarray, u: np.ndarray, margins: np.ndarray, brake=False) -> None:
        """Batched rollouts of ``u[idx]`` into the free slots (and brakes of the failed)."""
        venv = self.env
        rollout_batch(
            np.ascontiguousarray(idx, dtype=np.int64),
            venv._x,
            np.ascontiguousarray(u),
            *self._plant_args,
            self._ee_offset,
            self._centers,
            self._clearances,
            self._sigma_min,
            self._limits,
            np.ascontiguousarray(margins),
            self._backup,
            1 - self._cur,
            self._plan,
            self._pmin,
            self._states,
            self._code,
            self._lowest,
            self._steps,
            brake,
            venv._u_prev,
            self._brake,
        )

    def _accept(self, e: Any, margins: np.ndarray) -> None:
        """Make the rollouts just run for vehicles e (index or array) their last certified.

        The single certifier's ``_last_ok``, certified with ``margins``.
        """
        self._cur[e] = 1 - self._cur[e]
        self._ok_valid[e] = True
        self._ok_off[e] = 0
        self._ok_total[e] = self._steps[e]
        self._ok_margins[e] = margins

    def _continuation(self, e: int, x: np.ndarray, u_prev: np.ndarray, margins: np.ndarray):
        """:meth:`BackupCertifier.continuation` of vehicle e: ``(steps, min, plan[0])`` or None."""
        if not self._ok_valid[e]:
            return None
        c, off, total = self._cur[e], self._ok_off[e], self._ok_total[e]
        if (
            total - off < 2
            or self._plan[c, e, off].tobytes() != u_prev.tobytes()
            or self._states[c, e, off].tobytes() != x.tobytes()
            or self._ok_margins[e].tobytes() != margins.tobytes()
        ):
            return None
        off += 1
        self._ok_off[e] = off
        return total - off, float(self._pmin[c, e, off:total].min()), self._plan[c, e, off]

    def _step_margins(self, idx: np.ndarray) -> np.ndarray:
        """Every vehicle's margins this step (:meth:`SafetyFilter._margin_floor`)."""
        full = self._full
        floored = idx[np.any(full[idx] > 0.0, axis=1)]
        if floored.size == 0:
            return full
        h = np.zeros_like(full)
        barrier_values_batch(
            np.ascontiguousarray(floored),
            self.env._x,
            self._pk,
            self._ee_offset,
            self._centers,
            self._clearances,
            self._sigma_min,
            self._limits,
            h,
        )
        fresh = floored[~self._floor_set[floored]]
        self._floor[fresh] = full[fresh]
        self._floor_set[floored] = True
        hf, fl = h[floored], self._floor[floored]
        target = 0.9 * np.maximum(hf, 0.0)
        floor = np.where(hf >= fl, np.maximum(fl, target), target)
        self._floor[floored] = np.minimum(full[floored], floor)
        out = full.copy()
        out[floored] = self._floor[floored]
        return out

    def _filter(self, u_rl: np.ndarray, idx: np.ndarray) -> dict[str, Any]:
        """The candidate ladder of :meth:`SafetyFilter.filter_input` for vehicles ``idx``.

        The other vehicles (about to be reset) get ``u_rl`` and zero entries.
        """
        venv = self.env
        n = self.num_envs
        x, u_prev = venv._x, venv._u_prev
        applied = u_rl.copy()
        rung = np.zeros(n, dtype=np.int64)
        certified = np.zeros(n, dtype=np.bool_)
        steps = np.zeros(n, dtype=np.int64)
        margin = np.zeros(n)
        rollouts = np.zeros(n, dtype=np.int64)
        qp_status = np.full(n, None, dtype=object)
        margins = self._step_margins(idx)

        def settle(group: np.ndarray, u: np.ndarray, r: int, m: np.ndarray) -> np.ndarray:
            """Accept the certified of ``group`` at rung r; return the others."""
            rollouts[group] += 1
            ok = self._code[group] == 0
            e = group[ok]
            self._accept(e, m[e])
            applied[e] = u[e]
            rung[e] = r
            certified[e] = True
            steps[e] = self._steps[e]
            margin[e] = self._lowest[e]
            return group[~ok]

        if idx.size:
            self._certify(idx, u_rl, margins, brake=True)
        left = settle(idx, u_rl, 0, margins)
        if left.size == 0:
            return _decision(applied, rung, certified, steps, margin, rollouts, qp_status)
        anchor = u_rl.copy()
        with_projection = []
        if self.batched_projection:
            codes, projections = self._project_batch(left, u_rl, x, u_prev)
        else:
            codes, projections = np.full(left.size, proj.CODE_PYTHON), None
        paths = self.projection_paths
        paths["compiled"] += int(np.count_nonzero(codes == proj.CODE_SOLVED))
        paths["compiled_infeasible"] += int(np.count_nonzero(codes == proj.CODE_HELD))
        paths["single_filter"] += int(np.count_nonzero(codes == proj.CODE_PYTHON))
        for i, e in enumerate(left):
            if codes[i] == proj.CODE_SOLVED:
                anchor[e], qp_status[e] = projections[i], STATUS_SOLVED
                with_projection.append(e)
                continue
            if codes[i] == proj.CODE_HELD:
                qp_status[e] = STATUS_HELD
                continue
            ctx = build_context(venv.envs[e].model, x[e].copy(), float(self._t[e]))
            projection, qp_status[e] = self.filters[e]._project(u_rl[e], u_prev[e].copy(), ctx)
            if projection is not None:
                anchor[e] = projection
                with_projection.append(e)
        if with_projection:
            group = np.array(with_projection, dtype=np.int64)
            self._certify(group, anchor, margins)
            failed = set(settle(group, anchor, 1, margins).tolist())
            left = np.array([e for e in left if e not in with_projection or e in failed], np.int64)
        if left.size == 0:
            return _decision(applied, rung, certified, steps, margin, rollouts, qp_status)
        blend = 0.5 * (anchor + self._brake)
        self._certify(left, blend, margins)
        left = settle(left, blend, 2, margins)
        need_brake = []
        for e in left:
            cont = self._continuation(int(e), x[e], u_prev[e], margins[e])
            if cont is not None and cont[2].tobytes() == self._brake[e].tobytes():
                applied[e] = self._brake[e]
                rung[e], certified[e] = 3, True
                steps[e], margin[e] = cont[0], cont[1]
            else:
                need_brake.append(e)
        left = np.array(need_brake, dtype=np.int64)
        if left.size:
            self._certify(left, self._brake, margins)
            left = settle(left, self._brake, 3, margins)
        zero = left[np.any(margins[left] > 0, axis=1)] if left.size else left
        if zero.size:
            zeros = np.zeros_like(margins)
            self._certify(zero, self._brake, zeros)
            settle(zero, self._brake, 4, zeros)
        for e in left:
            if certified[e]:
                continue
            applied[e] = self._brake[e]
            rung[e] = 5
            steps[e], margin[e] = self._steps[e], self._lowest[e]
        return _decision(applied, rung, certified, steps, margin, rollouts, qp_status)

    # ---------------------------------------------------------- summary
    def _update_summary(self, active: np.ndarray, safety: dict[str, Any], cost: Any) -> None:
        s = self._summary
        a = active
        s["steps"] += a
        s["interventions"] += a & safety["intervened"]
        s["violations"] += a & (np.asarray(cost) > 0)
        s["uncertified"] += a & ~safety["certified"]
        s["rollouts"] += np.where(a, safety["rollouts"], 0)
        idx = np.flatnonzero(a)
        self._rungs[idx, safety["candidate"][idx]] += 1
        self._min_h[idx] = np.minimum(self._min_h[idx], safety["min_barrier"][idx])
        self._corr[idx] = self._corr[idx] + safety["relative_correction"][idx]

    def episode_summary(self, e: int) -> dict[str, Any]:
        """Vehicle e's :meth:`SafetyFilter.episode_summary` (this episode so far)."""
        s = {key: int(value[e]) for key, value in self._summary.items()}
        n = max(s["steps"], 1)
        counts = dict(zip(SOURCES, (int(c) for c in self._rungs[e]), strict=True))
        return {
            "steps": s["steps"],
            "interventions": s["interventions"],
            "intervention_rate": s["interventions"] / n,
            "mean_relative_correction": float(self._corr[e]) / n,
            "candidate_counts": counts,
            "rung_counts": dict(counts),  # deprecated (0.4)
            "uncertified_steps": s["uncertified"],
            "min_barrier": float(self._min_h[e]),
            "violations": s["violations"],
            "mean_rollouts": s["rollouts"] / n,
        }


def _decision(applied, rung, certified, steps, margin, rollouts, qp_status) -> dict[str, Any]:
    return {
        "applied_input": applied,
        "candidate": rung,
        "rung": rung.copy(),  # deprecated name of "candidate" (0.4), removed in 0.5
        "source": _SOURCES[rung],
        "certified": certified,
        "certificate_steps": steps,
        "certificate_margin": margin,
        "rollouts": rollouts,
        "qp_status": qp_status,
    }


def _merge(infos: dict[str, Any], key: str, done: np.ndarray) -> Any:
    """The step's own ``infos[key]``: from ``final_info`` for the ended vehicles."""
    main, fin = infos.get(key), infos["final_info"].get(key)
    if isinstance(main, dict) or isinstance(fin, dict):
        main, fin = main or {}, fin or {}
        return {
            k: _merge({k: main.get(k), "final_info": fin}, k, done)
            for k in dict.fromkeys([*main, *fin])
            if not k.startswith("_")
        }
    if main is None:
        return fin
    if fin is None:
        return main
    return np.where(done.reshape(-1, *([1] * (np.ndim(main) - 1))), fin, main)


def _masked(value: Any, mask: np.ndarray) -> Any:
    """``value`` in ``SyncVectorEnv``'s form where only ``mask`` has it (masks added)."""
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for key, item in value.items():
            if key.startswith("_"):
                continue
            out[key] = _masked(item, mask)
            out["_" + key] = mask.copy()
        return out
    arr = np.array(value, copy=True)
    arr[~mask] = None if arr.dtype == object else 0
    return arr


def _put(infos: dict[str, Any], extra: dict[str, Any], mask: np.ndarray) -> None:
    """Add ``extra``, in ``SyncVectorEnv``'s form for the vehicles of ``mask``, to ``infos``."""
    if not mask.any():
        return
    for key, value in extra.items():
        if isinstance(value, dict) and key in infos:  # reward_terms: one more entry
            infos[key].update(_masked(value, mask))
        else:
            infos[key] = _masked(value, mask)
            infos["_" + key] = mask.copy()
