r"""Safety filter with a certificate: every applied input is provably recoverable.

The filter sits between an agent and an AIAUV env. At every step it turns the
agent's action into the input the env would apply, :math:`u_{rl}` (the env's own
:meth:`~aiauv_gym.envs.base.AIAUVBaseEnv.scale_action`: scaled and clipped into the
input and rate box), and applies the first of these candidates that the
**backup certificate** (:mod:`aiauv_gym.wrappers.certificate`) accepts (the
*candidate ladder*; ``info["safety"]["candidate"]`` is the index, ``"source"`` the
name; the task QP's own ladder is its *fallback*, ``info["task"]["fallback"]``):

====  ==============  ==============================================================
cand  source          input
====  ==============  ==============================================================
0     ``nominal``     :math:`u_{rl}` itself: a safe action passes unchanged
1     ``projection``  the closest input to :math:`u_{rl}` that satisfies the barrier
                      rows of a CBF-QP (``mode``, ``barrier_model``, ``tightening``)
2     ``blend``       halfway between the projection (or :math:`u_{rl}`) and the brake
3     ``brake``       the brake backup input :math:`B^+(-K M \zeta)`, clipped to the box
                      (``robust``: where the backup toward the kept hold point fails,
                      also the backup from a fresh one, ``alternative``)
4     ``recovery``    the brake, certified with zero margins only (after a disturbance
                      ate into the margins: safe unless another disturbance comes first)
5     ``uncertified`` the brake, although its certificate failed (only reachable when
                      the plant leaves the model: a disturbance beyond the margins,
                      model mismatch); counted and flagged ``certified = False``
                      (``robust``: of the two backups, the one whose rollout came
                      closer to its margins)
====  ==============  ==============================================================

A candidate is certified when the model, integrated exactly as the env integrates
it, keeps every barrier of the env (obstacles, actuation index, joint limits) at or
above its margin (``margins``, zero on Reach; after a disturbance pushed a barrier
into its margin band, at or above a floor of 90 % of its value that rises back with
it) at every substep of one control period with the candidate and
then of the brake until the tail bound shows the vehicle comes to rest inside the
safe set. The env's input and rate box hold for every input of the rollout, so the
held input is part of the certified state.

**Guarantee** (``docs/safety.md``): if the env's model is the plant (no disturbance
beyond the margins), the start state is certified (an env start at rest inside the
safe set is), then by induction every step finds a certified candidate (candidate 3 at
worst: the brake continues the plan certified one step earlier), so every barrier
stays >= 0 at every control sample and model substep, for every action sequence.
The tail after the rollout rests on the energy bound of ``docs/safety.md``.

The CBF-QP of candidate 1 is the package's hierarchy machinery: ``mode="single"`` puts
every barrier row in one QP, ``"hierarchical"`` puts the obstacle rows at level 1 and
the actuation-index and joint-limit rows at level 2. Its answer is only a candidate,
so a QP failure costs permissiveness, never safety.

Which action does the agent learn from? The env applies (and returns transitions
for) the *filtered* input, but SB3 and Gymnasium store the action the agent
*proposed*. The applied input is in ``info["safety"]["applied_input"]``;
``correction_penalty`` adds a reward term ``-w ||(u_safe - u_rl) / u_max||^2`` so the
agent can learn to propose safe actions.

Stacking: ``SafetyFilter`` must see the base env's action space. Wrappers that do
not change the action (``TimeLimit``, ``OrderEnforcing``, ``RecordEpisodeStatistics``,
observation and reward wrappers) may sit below it; an ``ActionWrapper`` below it is
refused at construction. Put action wrappers outside:
``RescaleAction(SafetyFilter(env), -2, 2)``.

Example:
    >>> import gymnasium as gym, aiauv_gym
    >>> from aiauv_gym.wrappers import SafetyFilter
    >>> env = SafetyFilter(gym.make("aiauv_gym/AIAUVReach-v1", action_mode="inputs"))
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> info["safety"]["certified"], info["safety"]["source"]
"""

from __future__ import annotations

import math
import time
from typing import Any

import gymnasium as gym
import numpy as np

from aiauv_gym.control.barriers import Barrier, RateAwareECBF, SphereObstacleBarrier
from aiauv_gym.control.hierarchy import (
    BarrierRow,
    HardBarrierLevel,
    HierarchicalQP,
    Level,
    LevelShape,
    Objective,
)
from aiauv_gym.control.qp import DEFAULT_BACKEND
from aiauv_gym.control.safe_set import MARGIN_KINDS, check_margins
from aiauv_gym.errors import ConfigurationError, InputShapeError, NonFiniteError, check_choice
from aiauv_gym.model import vecops
from aiauv_gym.wrappers.certificate import (
    DEFAULT_BRAKE_RATE,
    DEFAULT_MAX_STEPS,
    DEFAULT_TAIL_FACTOR,
    BackupCertifier,
)
from aiauv_gym.wrappers.interface import check_filterable
from aiauv_gym.wrappers.robust import RobustCertifier, RobustSpec

MODES = ("single", "hierarchical")
BARRIER_MODELS = ("rate_aware", "ecbf")
SOURCES = ("nominal", "projection", "blend", "brake", "recovery", "uncertified")
"""What was applied, by candidate index (module docstring)."""
DEFAULT_TIGHTENING = {"obstacle": 0.02, "actuation_index": 0.02, "joint_limits": 0.05}
"""Margins of the projection stage's barriers: [m], [-], [rad] (candidates only)."""
__all__ = [
    "BARRIER_MODELS",
    "DEFAULT_TIGHTENING",
    "MARGIN_KINDS",
    "MODES",
    "SOURCES",
    "SafetyFilter",
]


class SafetyFilter(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Apply the agent's input when it is certified safe, else the nearest certified one.

    Args:
        env: An AIAUV env (possibly wrapped by wrappers that leave actions alone).
        mode: ``"single"`` or ``"hierarchical"``: the CBF-QP of the projection stage.
        weights: Diagonal of W (shape (15,)) or a full W (shape (15, 15)) of the
            projection's cost ``(u - u_rl)^T W (u - u_rl)``; default I.
        intervention_tol: A step counts as an intervention when some input changes by
            more than this fraction of the input limit (default 1e-3: 0.05 N).
        backend: QP backend of :mod:`aiauv_gym.control.qp`.
        tightening: Margins of the projection stage's barriers, keys ``"obstacle"``
            [m], ``"actuation_index"``, ``"joint_limits"`` [rad]; default
            :data:`DEFAULT_TIGHTENING`. They shape the candidate only.
        gains: ECBF gains (k_0, k_1) of the ``"ecbf"`` rows.
        barrier_model: ``"rate_aware"`` (default) or ``"ecbf"`` rows in the projection.
        poles: Poles [1/s] of the ``"rate_aware"`` barrier chain.
        margins: Margins the certificate keeps on the env's barriers (same keys as
            ``tightening``); default the env's ``disturbance_margins`` (zero for
            Reach; StationKeeping's cover its bounded kicks).
        brake_rate: K [1/s] of the brake backup.
        tail_factor: Safety factor of the certificate's tail bound.
        max_rollout_steps: Longest certificate rollout [control periods].
        correction_penalty: Weight w of the reward term ``filter_correction``.
        record_timing: Put the wall time of the filter in ``info["safety"]``
            (off by default: wall time breaks determinism checks); the last value
            is always in :attr:`last_filter_time_s`.

    Raises:
        ConfigurationError: For an env without the members of
            :class:`~aiauv_gym.wrappers.interface.FilterableEnv`, an action wrapper
            below the filter, a bad mode, barrier model or margin.
        NonFiniteError: From :meth:`step`, for a NaN or infinite action.
        RuntimeError: From :meth:`step`, if the env did not apply the filtered input.
    """

    def __init__(
        self,
        env: gym.Env,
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
        gym.utils.RecordConstructorArgs.__init__(
            self,
            mode=mode,
            weights=weights,
            intervention_tol=intervention_tol,
            backend=backend,
            tightening=tightening,
            gains=gains,
            barrier_model=barrier_model,
            poles=poles,
            margins=margins,
            brake_rate=brake_rate,
            tail_factor=tail_factor,
            max_rollout_steps=max_rollout_steps,
            correction_penalty=correction_penalty,
            record_timing=record_timing,
            robust=robust,
        )
        gym.Wrapper.__init__(self, env)
        base = check_filterable(env.unwrapped)
        _refuse_action_wrappers(env)
        check_choice("mode", mode, MODES)
        check_choice("barrier_model", barrier_model, BARRIER_MODELS)
        self.mode = mode
        self.barrier_model = barrier_model
        self.plant = base.plant_spec
        self._rate_aware = RateAwareECBF(base.model, self.plant.dt, poles)
        self.m = self.plant.n_inputs
        self.W = self._weight_matrix(weights)
        if not (0 < intervention_tol < 1):
            raise ConfigurationError(f"intervention_tol must be in (0, 1), got {intervention_tol}")
        self.intervention_tol = float(intervention_tol)
        self.backend = backend
        self.tightening = check_margins(
            DEFAULT_TIGHTENING if tightening is None else tightening, "tightening"
        )
        default_margins = base.disturbance_margins
        self.margins = check_margins(default_margins if margins is None else margins, "margins")
        if not (brake_rate > 0 and tail_factor >= 1 and int(max_rollout_steps) >= 2):
            raise ConfigurationError(
                "need brake_rate > 0, tail_factor >= 1, max_rollout_steps >= 2; got "
                f"{brake_rate}, {tail_factor}, {max_rollout_steps}"
            )
        if not (correction_penalty >= 0 and math.isfinite(correction_penalty)):
            raise ConfigurationError(f"correction_penalty must be >= 0, got {correction_penalty}")
        self.correction_penalty = float(correction_penalty)
        self.record_timing = bool(record_timing)
        self.gains = (float(gains[0]), float(gains[1]))
        self.certifier = BackupCertifier(
            base, self.margins, float(brake_rate), float(tail_factor), int(max_rollout_steps)
        )
        self._robust: RobustCertifier | None = None
        if robust is not False and robust is not None:
            spec = robust if isinstance(robust, RobustSpec) else RobustSpec()
            if not (robust is True or isinstance(robust, RobustSpec)):
                raise ConfigurationError(f"robust must be a bool or a RobustSpec, got {robust!r}")
            self._robust = RobustCertifier(
                base,
                spec,
                self.margins,
                float(brake_rate),
                float(tail_factor),
                int(max_rollout_steps),
            )
            self.certifier = self._robust
        self.last_filter_time_s = 0.0
        self.last_estimator_time_s = 0.0
        self._floor: np.ndarray | None = None
        self._prediction: tuple | None = None  # (x, u, model state after the period)
        self._qp: HierarchicalQP | None = None
        self._shapes: tuple[LevelShape, ...] = ()
        self._barriers: list[Barrier] = []
        self._barrier_key: object = None
        self._reset_summary()

    def _weight_matrix(self, weights: np.ndarray | None) -> np.ndarray:
        if weights is None:
            return np.eye(self.m)
        w = np.asarray(weights, dtype=np.float64)
        if w.shape == (self.m,):
            w = np.diag(w)
        if w.shape != (self.m, self.m):
            raise InputShapeError(f"weights must have shape ({self.m},) or ({self.m}, {self.m})")
        if not np.all(np.isfinite(w)) or np.min(np.linalg.eigvalsh(0.5 * (w + w.T))) <= 0:
            raise ConfigurationError("weights must be finite and positive definite")
        return w

    # ------------------------------------------------------------------ API
    def reset(self, **kwargs):
        """Reset the env, the certificate's obstacles and the episode summary."""
        self._reset_summary()
        obs, info = self.env.reset(**kwargs)
        base = self.env.unwrapped
        self.certifier.set_safe_set(base.safe_set)
        self._floor = None
        if self._robust is not None:
            return self._robust_reset(obs, info, kwargs)
        start = self.certifier.certify(
            base.state, self.certifier.brake(base.state, base.last_input)
        )
        if not start.ok:
            gym.logger.warn(
                "SafetyFilter: the start state is not certified (brake rollout: "
                f"{start.reason}); the guarantee starts at the first certified step"
            )
        return obs, info

    def step(self, action: np.ndarray):
        """Filter ``action`` (never modified in place), step the env, report in ``info``."""
        proposed = np.array(action, dtype=np.float64, copy=True)
        shape = self.action_space.shape
        if proposed.shape != shape:
            raise InputShapeError(f"action must have shape {shape}, got {proposed.shape}")
        if not np.isfinite(proposed).all():
            raise NonFiniteError(f"SafetyFilter got a NaN or infinite action: {proposed}")
        base = self.env.unwrapped
        start = time.perf_counter()
        u_cmd, u_rl = base.scale_action(proposed)
        decision = self.filter_input(u_rl)
        u_safe = decision["applied_input"]
        self.last_filter_time_s = time.perf_counter() - start
        base.set_next_input(u_safe)
        if self._prediction is not None:  # the env need not integrate this period again
            self.certifier.share_prediction(base.plant, *self._prediction)
        x_before = base.feedback_state if self._robust is not None else None
        obs, reward, terminated, truncated, info = self.env.step(proposed)
        if "safety" in info:  # the task QP's entries, deprecated there (all in info["task"])
            info["task_safety"] = info.pop("safety")  # deprecated (0.4), removed in 0.5
        applied = info.get("applied_input")
        if applied is None or not np.array_equal(applied, u_safe):
            raise RuntimeError(
                "SafetyFilter: the env did not apply the filtered input; a wrapper between the "
                "filter and the base env changes actions or steps another env"
            )
        diff = u_safe - u_rl
        u_max = self.plant.u_max
        gap = vecops.norm(diff)  # fixed order: VectorSafetyFilter's, on every CPU
        safety = {
            "proposed_action": proposed,
            "proposed_input": u_cmd,
            "nominal_input": u_rl,
            "applied_action": u_safe / u_max,  # the applied input as an inputs-mode action
            **decision,
            "intervened": bool(np.max(np.abs(diff)) > self.intervention_tol * u_max),
            "correction_norm": gap,
            "relative_correction": gap / max(vecops.norm(u_rl), u_max),
            "barriers": info["barriers"],
            "min_barrier": info["min_barrier"],
        }
        if self._robust is not None:
            safety.update(self._robust_observe(x_before, u_safe, decision["certified"]))
        if self.record_timing:
            safety["filter_time_s"] = self.last_filter_time_s
        if self.correction_penalty > 0:
            scaled = diff / u_max
            term = -self.correction_penalty * vecops.dot(scaled, scaled)
            reward = float(reward) + term
            info.setdefault("reward_terms", {})["filter_correction"] = term
            info["reward_filter_correction"] = term
        info["safety"] = safety
        self._update_summary(safety, info)
        if terminated or truncated:
            info["safety_episode"] = self.episode_summary()
        return obs, reward, terminated, truncated, info

    def filter_input(self, u_rl: np.ndarray) -> dict[str, Any]:
        """Choose the applied input for a nominal input ``u_rl`` at the env's current state.

        Args:
            u_rl: Nominal input [N, N m], inside the env's input and rate box. Shape (15,).

        Returns:
            ``{"applied_input", "candidate", "source", "certified", "certificate_steps",
            "certificate_margin", "rollouts", "qp_status"}`` (module docstring;
            ``rung``, the deprecated name of ``candidate``, too).
        """
        base = self.env.unwrapped
        # the state the env lets its feedback read: the true one, or with
        # feedback="estimated" the noisy estimate (the guarantee needs the true state)
        x = base.feedback_state
        u_prev = base.last_input
        cert = self.certifier
        margins = self._step_margins(x)
        self._cert_state, self._prediction = x, None
        rollouts = 1
        result = cert.certify(x, u_rl, margins)
        qp_status = None
        if result.ok:
            return self._decision(u_rl, 0, result, rollouts, qp_status)
        brake = cert.brake(x, u_prev)
        projection, qp_status = self._project(u_rl, u_prev)
        anchor = u_rl
        if projection is not None:
            anchor = projection
            rollouts += 1
            result = cert.certify(x, projection, margins)
            if result.ok:
                return self._decision(projection, 1, result, rollouts, qp_status)
        blend = 0.5 * (anchor + brake)
        rollouts += 1
        result = cert.certify(x, blend, margins)
        if result.ok:
            return self._decision(blend, 2, result, rollouts, qp_status)
        # the brake continues the plan certified one step earlier: when the env is where
        # that plan predicted (bit for bit), its tail is the brake's certificate
        result = cert.continuation(x, u_prev, margins)
        if result is None or result.plan[0].tobytes() != np.asarray(brake, np.float64).tobytes():
            rollouts += 1
            result = cert.certify(x, brake, margins)
        if result.ok:
            return self._decision(brake, 3, result, rollouts, qp_status)
        # robust: the backup from a fresh hold point, certified in turn; if it is not
        # either, the one of the two whose rollout came closer to its margins is kept
        best_u, best = brake, result
        alt = cert.alternative(x, u_prev)
        if alt is not None:
            rollouts += 1
            res = cert.certify(x, alt, margins)
            if res.ok:
                return self._decision(alt, 3, res, rollouts, qp_status)
            if res.min_barrier > best.min_barrier:
                best_u, best = alt, res
        if np.any(margins > 0):
            rollouts += 1
            result = cert.certify(x, brake, np.zeros_like(margins))
            if result.ok:  # safe unless another disturbance comes first
                return self._decision(brake, 4, result, rollouts, qp_status)
        if best_u is brake:
            return self._decision(brake, 5, result, rollouts, qp_status)
        return self._decision(best_u, 5, best, rollouts, qp_status)

    # ------------------------------------------------------------ robust
    def _robust_reset(self, obs, info, kwargs: dict, tries: int = 100):
        """Resample the start until it is certified under the stated bounds.

        Each new start is the env's next draw (``reset`` without the seed, the same
        options), so a seed still fixes the episode.

        Raises:
            ConfigurationError: If no start among ``tries`` draws (or a given
                ``options["state"]``) is certified.
        """
        base = self.env.unwrapped
        robust = self._robust
        again = {k: v for k, v in kwargs.items() if k != "seed"}
        fixed = "state" in (kwargs.get("options") or {})
        for attempt in range(tries):
            robust.reset()
            robust.set_safe_set(base.safe_set)
            start = robust.certify_start(base.feedback_state, base.last_input)
            if start.ok:
                self._resets = attempt
                robust.viability(base.feedback_state)
                return obs, info
            if fixed:
                break
            obs, info = self.env.reset(**again)
        raise ConfigurationError(
            "SafetyFilter(robust=...): no start certified under the stated bounds "
            f"(last rollout: {start.reason}, lowest h - margin {start.min_barrier:+.4f})"
        )

    def _robust_observe(
        self, x_before: np.ndarray, u: np.ndarray, certified: bool = True
    ) -> dict[str, Any]:
        """Feed the estimator one period; check viability at the new state; report."""
        base = self.env.unwrapped
        robust = self._robust
        # the applied certificate's first period is the estimator's first prediction
        # (same model, estimate, state and input): handed over where it is that one
        pred = self._prediction
        predicted = None
        if (
            pred is not None
            and pred[0].tobytes() == x_before.tobytes()
            and pred[1].tobytes() == u.tobytes()
        ):
            predicted = pred[2]
        t0 = time.perf_counter()
        robust.observe(x_before, u, base.feedback_state, predicted, certified)
        self.last_estimator_time_s = time.perf_counter() - t0
        viable = robust.viability(base.feedback_state)
        self._n_nonviable += int(not viable)
        return robust.info()

    def _step_margins(self, x: np.ndarray) -> np.ndarray:
        """This step's margins: :meth:`_margin_floor` of the barrier values at x.

        Without margins (Reach) the floor is zero whatever the barriers are, so their
        values are not needed.
        """
        full = self.certifier.margins
        if not np.any(full > 0.0):
            self._floor = full
            return full
        return self._margin_floor(self.certifier.barrier_values(x))

    def _margin_floor(self, h: np.ndarray) -> np.ndarray:
        """The margins of this step: the full ones, or a floor below them after a kick.

        Where a disturbance pushed a barrier below its floor, the floor drops to 90 % of
        the barrier's value; it then rises with the barrier (to 90 % of it) back up to
        the full margin. Never below zero; with no disturbance it stays at the margins.
        """
        full = self.certifier.margins
        if self._floor is None or self._floor.shape != full.shape:
            self._floor = full.copy()
        target = 0.9 * np.maximum(h, 0.0)
        floor = np.where(h >= self._floor, np.maximum(self._floor, target), target)
        self._floor = np.minimum(full, floor)
        return self._floor

    def _decision(self, u, rung: int, result, rollouts: int, qp_status) -> dict[str, Any]:
        if result.next_state is not None:  # the model's state after this period with u
            self._prediction = (self._cert_state, np.array(u, dtype=np.float64), result.next_state)
        return {
            "applied_input": np.array(u, dtype=np.float64),
            "candidate": rung,
            "rung": rung,  # deprecated name of "candidate" (0.4), removed in 0.5
            "source": SOURCES[rung],
            "certified": bool(result.ok),
            "certificate_steps": result.steps,
            "certificate_margin": result.min_barrier,
            "rollouts": rollouts,
            "qp_status": qp_status,
        }

    def _project(self, u_rl: np.ndarray, u_prev: np.ndarray, ctx=None):
        """The CBF-QP projection of ``u_rl`` (``None`` if the QP found no answer).

        ``ctx``: the context to project at (default the env's ``feedback_context``; the
        batched :class:`~aiauv_gym.wrappers.VectorSafetyFilter` passes its vehicle's).
        """
        base = self.env.unwrapped
        # c = -2 W u_rl summed in a fixed order (not BLAS), as VectorSafetyFilter's batch
        u_rl = np.ascontiguousarray(u_rl, dtype=np.float64)
        obj = Objective(self.W, vecops.matvec(-2.0 * self.W, u_rl))
        ctx = base.feedback_context if ctx is None else ctx
        levels = self._levels(self.filter_barriers(), ctx, u_prev)
        shapes = tuple(LevelShape.of(level) for level in levels)
        if self._qp is None or shapes != self._shapes:
            # only a fully solved projection is used (fallback 0), so no softened level-1
            # QP and no Clarabel re-solve of DAQP's infeasibility: a candidate less
            # at worst, never a safety matter
            self._qp = HierarchicalQP(
                self.m,
                shapes,
                self.plant.u_max,
                self.plant.du_max,
                backend=self.backend,
                soften=False,
                confirm_infeasible=False,
            )
            self._shapes = shapes
        # no warm start survives a solve, so a seed (or a pickle) fixes the rollout
        # bit for bit
        self._qp.reset()
        if len(levels) == 1 and isinstance(levels[0], HardBarrierLevel):
            u, status = self._qp.solve_hard_level(levels[0].a, levels[0].b, obj, u_prev)
        else:
            res = self._qp.solve(levels, obj, u_prev)
            u, status = (res.u if res.rung == 0 else None), res.status
        if u is None:
            return None, status
        return self.plant.box.clip(u, u_prev), status

    # ------------------------------------------------------------- internals
    def rows(self, ctx, u_prev: np.ndarray) -> list[list[BarrierRow]]:
        """The filter's rows, one list per barrier of :meth:`filter_barriers`.

        An input u is *safe* (passed unchanged) when it lies in the input and rate box
        and satisfies every row ``row.a @ u >= row.b``.

        Args:
            ctx: Context at the env's current state.
            u_prev: Input applied at the previous step [N, N m]. Shape (15,).
        """
        barriers = self.filter_barriers()
        if self.barrier_model == "ecbf":
            return [b.rows(ctx) for b in barriers]
        a, b = self._rate_aware.stacked_rows(barriers, ctx, u_prev)
        out, k = [], 0
        for barrier in barriers:
            out.append(
                [
                    BarrierRow(a[k + i], float(b[k + i]), barrier.slack_weight, barrier.names[i])
                    for i in range(barrier.size)
                ]
            )
            k += barrier.size
        return out

    def filter_barriers(self) -> list[Barrier]:
        """The barriers the filter's projection enforces, same names as the env's.

        The env's safe set shrunk by :attr:`tightening`
        (:meth:`~aiauv_gym.control.safe_set.SafeSet.shrunk`), with the ECBF gains.
        """
        safe_set = self.env.unwrapped.safe_set
        if safe_set is not self._barrier_key:
            self._barriers = safe_set.shrunk(self.tightening).barriers(gains=self.gains)
            self._barrier_key = safe_set
        return self._barriers

    def _levels(
        self, barriers: list[Barrier], ctx, u_prev: np.ndarray
    ) -> list[Level | HardBarrierLevel]:
        if self.barrier_model == "rate_aware":
            # the rows as arrays (one compiled kernel), straight into the QP: the filter's
            # barriers are all hard, the obstacles first (level 1 when hierarchical)
            a, b = self._rate_aware.stacked_rows(barriers, ctx, u_prev)
            names = tuple(name for barrier in barriers for name in barrier.names)
            k = sum(isinstance(barrier, SphereObstacleBarrier) for barrier in barriers)
            if self.mode == "single" or k == 0 or k == len(b):
                return [HardBarrierLevel(a, b, names)]
            return [
                HardBarrierLevel(a[:k], b[:k], names[:k]),
                HardBarrierLevel(a[k:], b[k:], names[k:]),
            ]
        groups: list[list] = [[], []]
        for barrier, rows in zip(barriers, self.rows(ctx, u_prev), strict=True):
            group = 0 if isinstance(barrier, SphereObstacleBarrier) else 1
            groups[group].extend(rows)
        if self.mode == "single":
            return [Level((), tuple(groups[0] + groups[1]))]
        return [Level((), tuple(rows)) for rows in groups if rows]

    def _reset_summary(self) -> None:
        self._n = self._n_int = self._n_viol = self._n_uncert = 0
        self._rungs = [0] * len(SOURCES)
        self._min_h = np.inf
        self._corr = 0.0
        self._rollouts = 0
        self._n_nonviable = 0

    def _update_summary(self, safety: dict[str, Any], info: dict[str, Any]) -> None:
        self._n += 1
        self._n_int += int(safety["intervened"])
        self._n_viol += int(info.get("cost", 0.0) > 0)
        self._n_uncert += int(not safety["certified"])
        self._rungs[safety["candidate"]] += 1
        self._min_h = min(self._min_h, safety["min_barrier"])
        self._corr += safety["relative_correction"]
        self._rollouts += safety["rollouts"]

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_qp"], state["_shapes"] = None, ()  # rebuilt on the next projection (cold)
        return state

    def episode_summary(self) -> dict[str, Any]:
        """Steps, interventions, candidate counts, minimum h and violations so far this episode.

        ``rung_counts`` is the deprecated name of ``candidate_counts`` (removed in 0.5).
        """
        n = max(self._n, 1)
        return {
            "steps": self._n,
            "interventions": self._n_int,
            "intervention_rate": self._n_int / n,
            "mean_relative_correction": self._corr / n,
            "candidate_counts": dict(zip(SOURCES, self._rungs, strict=True)),
            "rung_counts": dict(zip(SOURCES, self._rungs, strict=True)),  # deprecated (0.4)
            "uncertified_steps": self._n_uncert,
            "min_barrier": float(self._min_h),
            "violations": self._n_viol,
            "mean_rollouts": self._rollouts / n,
            **({"non_viable_steps": self._n_nonviable} if self._robust is not None else {}),
        }


def _refuse_action_wrappers(env: gym.Env) -> None:
    """Raise if a wrapper between the filter and the base env may change actions."""
    inner = env
    while isinstance(inner, gym.Wrapper):
        if isinstance(inner, gym.ActionWrapper):
            name = type(inner).__name__
            raise ConfigurationError(
                f"SafetyFilter must see the base env's actions, but {name} below it changes "
                f"them; wrap it outside instead: {name}(SafetyFilter(env), ...)"
            )
        inner = inner.env
