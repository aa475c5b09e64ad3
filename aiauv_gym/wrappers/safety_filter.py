r"""CBF safety filter: the closest safe input to the agent's, by the controller's QP machinery.

At every step the filter turns the agent's action into the nominal input the env
would apply, :math:`u_{rl}` (scaled by ``u_max`` and clipped into the env's input and
rate box), and solves

.. math::

    \min_u \; (u - u_{rl})^\top W (u - u_{rl}) \quad \text{s.t.} \quad
    a_k^\top u \ge b_k \ \ \forall k, \quad
    \max(-u_{\max}, u_{\text{prev}} - \Delta u_{\max}) \le u
        \le \min(u_{\max}, u_{\text{prev}} + \Delta u_{\max}),

where each :math:`a_k^\top u \ge b_k` is a barrier row of one of the env's barriers
(the :mod:`aiauv_gym.control.barriers` objects of ``env.unwrapped.barriers``: obstacle,
actuation index, joint limits) at the current state, and the box is the env's own
(same ``u_max``, same ``du_max``).

Barrier rows (``barrier_model``):

* ``"rate_aware"`` (default): the sampled relative-degree-3 rows of
  :class:`~aiauv_gym.control.barriers.RateAwareECBF`, which treat the held input as
  state and its change as the input, so the rows stay satisfiable under the rate
  bound (an input towards a limit is taken back in time, one rate step at a time).
  Costs one extra model evaluation per step.
* ``"ecbf"``: the plain relative-degree-2 ECBF rows of
  :meth:`~aiauv_gym.control.barriers.Barrier.rows` (gains ``gains``). They ignore the
  rate bound: worst-case agents (joint torques held into a limit, bang-bang, full
  thrust with joints towards the obstacle) drive the QP infeasible and cross joint
  limits by up to 1.9 rad over 12 seeded 100-step episodes, against a minimum h of
  +0.02 with ``"rate_aware"`` (``tests/test_safety_filter.py``).

The QP is a
:class:`~aiauv_gym.control.hierarchy.HierarchicalQP` with ``H = W`` and
``c = -2 W u_rl``. Because the box is the env's, the env applies the filtered input
unchanged (``info["input_clipped"]`` stays False): clipping after the filter would
void its guarantee.

Modes:

* ``"single"`` (default): one level, every barrier row hard.
* ``"hierarchical"``: strict priority through the same hierarchy code. Level 1 holds
  the obstacle rows, level 2 the actuation-index and joint-limit rows; the agent's
  objective is the cost of every level, so it has the lowest priority and never
  trades against a barrier. When the rows cannot all hold, the fallback keeps
  collision avoidance (rung 1) instead of softening every barrier (rung 2). Level 2
  keeps level 1's rows at least as satisfied as level 1's solution did (the
  hierarchy's carried rows), so this mode can be more conservative than ``"single"``.

Infeasible QPs use the hierarchy's documented fallback ladder (rung 2: barriers
softened with a large penalty; rung 3: previous input held); the rung and status are
in ``info["safety"]``.

Sampling: both row kinds rest on a model of the step (continuous-time for
``"ecbf"``, a Taylor step for ``"rate_aware"``), while the env holds the input for a
whole control period (0.1 s) and the joints are fast, so h can dip a few hundredths
below the rows' bound. The filter
therefore enforces *tightened* copies of the env's barriers, built with the same
classes: the obstacle margin grows by ``tightening["obstacle"]`` [m], ``sigma_min``
by ``tightening["actuation_index"]`` and each joint range shrinks by
``tightening["joint_limits"]`` [rad] at both ends. The env's own barriers (those of
``info["cost"]``) then stay >= 0. ``tightening={}`` turns this off.

Which action does the agent learn from? The env receives (and returns transitions
for) the *filtered* action, but SB3 and Gymnasium store the action the agent
*proposed* in their buffers: the agent learns as if its proposal had been applied
and the filter were part of the environment. The applied action is in
``info["safety"]["applied_action"]`` for algorithms that want to learn from it.

Example:
    >>> import gymnasium as gym, aiauv_gym
    >>> from aiauv_gym.wrappers import SafetyFilter
    >>> env = SafetyFilter(gym.make("aiauv_gym/AIAUVReach-v0"))
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> info["safety"]["intervened"]
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from aiauv_gym.control.barriers import (
    ActuationIndexBarrier,
    Barrier,
    JointLimitBarriers,
    RateAwareECBF,
    SphereObstacleBarrier,
)
from aiauv_gym.control.hierarchy import BarrierRow, HierarchicalQP, Level, LevelShape, Objective
from aiauv_gym.control.qp import DEFAULT_BACKEND
from aiauv_gym.errors import ConfigurationError, InputShapeError, NonFiniteError

MODES = ("single", "hierarchical")
BARRIER_MODELS = ("rate_aware", "ecbf")
DEFAULT_TIGHTENING = {"obstacle": 0.02, "actuation_index": 0.02, "joint_limits": 0.05}
"""Default robustness margins of the filter's barriers: [m], [-], [rad]."""


class SafetyFilter(gym.Wrapper):
    """Minimally modify the agent's action so that every ECBF row holds.

    Args:
        env: An AIAUV env (possibly wrapped); its unwrapped env provides ``barriers``,
            ``context``, ``last_input``, ``input_box``, ``input_limit``, ``du_max``.
        mode: ``"single"`` or ``"hierarchical"`` (see the module docstring).
        weights: Diagonal of W (shape (15,)) or a full W (shape (15, 15)); default I.
        intervention_tol: ``||u_safe - u_rl||`` above which a step counts as an
            intervention [N, N m].
        backend: QP backend of :mod:`aiauv_gym.control.qp`.
        tightening: Robustness margins per barrier kind, keys ``"obstacle"`` [m],
            ``"actuation_index"`` and ``"joint_limits"`` [rad]; missing keys are 0.
            Default :data:`DEFAULT_TIGHTENING`.
        gains: ECBF gains (k_0, k_1) of the ``"ecbf"`` rows.
        barrier_model: ``"rate_aware"`` (default) or ``"ecbf"`` (module docstring).
        poles: Poles [1/s] of the ``"rate_aware"`` barrier chain.

    Raises:
        ConfigurationError: For an env without the AIAUV attributes, a bad mode or
            barrier model.
        NonFiniteError: From :meth:`step`, for a NaN or infinite action.
    """

    def __init__(
        self,
        env: gym.Env,
        mode: str = "single",
        weights: np.ndarray | None = None,
        intervention_tol: float = 1e-6,
        backend: str = DEFAULT_BACKEND,
        tightening: dict[str, float] | None = None,
        gains: tuple[float, float] = (3.0, 4.0),
        barrier_model: str = "rate_aware",
        poles: tuple[float, float, float] = (1.0, 2.0, 6.0),
    ) -> None:
        super().__init__(env)
        base = env.unwrapped
        for attr in ("obstacles", "context", "scale_action", "input_limit", "du_max"):
            if not hasattr(base, attr):
                raise ConfigurationError(f"SafetyFilter needs an AIAUV env; {base!r} has no {attr}")
        if mode not in MODES:
            raise ConfigurationError(f"mode must be one of {MODES}, got {mode!r}")
        if barrier_model not in BARRIER_MODELS:
            raise ConfigurationError(
                f"barrier_model must be one of {BARRIER_MODELS}, got {barrier_model!r}"
            )
        self.mode = mode
        self.barrier_model = barrier_model
        self._rate_aware = RateAwareECBF(base.model, base.dt, poles)
        self.m = base.n_inputs
        self.W = self._weight_matrix(weights)
        self.intervention_tol = float(intervention_tol)
        self.backend = backend
        tight = dict(DEFAULT_TIGHTENING if tightening is None else tightening)
        unknown = set(tight) - set(DEFAULT_TIGHTENING)
        if unknown or any(not v >= 0 for v in tight.values()):
            raise ConfigurationError(
                f"tightening takes values >= 0 for {sorted(DEFAULT_TIGHTENING)}, got {tight}"
            )
        self.tightening = {k: float(tight.get(k, 0.0)) for k in DEFAULT_TIGHTENING}
        self.gains = (float(gains[0]), float(gains[1]))
        self._barriers: list[Barrier] = []
        self._barrier_key: object = None
        self._qp: HierarchicalQP | None = None
        self._shapes: tuple[LevelShape, ...] = ()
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
        """Reset the env and the episode summary."""
        self._reset_summary()
        return self.env.reset(**kwargs)

    def step(self, action: np.ndarray):
        """Filter ``action`` (never modified in place), step the env, report in ``info``."""
        proposed = np.array(action, dtype=np.float64, copy=True)
        if proposed.shape != (self.m,):
            raise InputShapeError(f"action must have shape ({self.m},), got {proposed.shape}")
        if not np.isfinite(proposed).all():
            raise NonFiniteError(f"SafetyFilter got a NaN or infinite action: {proposed}")
        base = self.env.unwrapped
        u_cmd, u_rl = base.scale_action(proposed)
        values, result = self.filter_input(u_rl)
        u_safe = result.u
        applied = u_safe / base.input_limit
        obs, reward, terminated, truncated, info = self.env.step(applied)
        diff = u_safe - u_rl
        gap = math.sqrt(float(diff @ diff))
        safety = {
            "proposed_action": proposed,
            "proposed_input": u_cmd,
            "nominal_input": u_rl,
            "applied_action": applied,
            "applied_input": u_safe.copy(),
            "intervened": gap > self.intervention_tol,
            "correction_norm": gap,
            "barriers": values,
            "min_barrier": min(values.values()),
            "qp_status": result.status,
            "fallback_rung": result.rung,
            "qp_message": result.message,
            "solve_time_s": result.solve_time_s,
        }
        info["safety"] = safety
        self._update_summary(safety, info)
        if terminated or truncated:
            info["safety_episode"] = self.episode_summary()
        return obs, reward, terminated, truncated, info

    def filter_input(self, u_rl: np.ndarray):
        """Solve the filter QP at the env's current state for a nominal input ``u_rl``.

        Returns:
            ``(barrier values {name: h}, HierarchyResult)``.
        """
        base = self.env.unwrapped
        u_prev, obj = base.last_input, Objective(self.W, -2.0 * self.W @ u_rl)
        levels = self._levels(self.filter_barriers(), base.context, u_prev)
        result = self._hierarchy(levels, base).solve(levels, obj, u_prev)
        return base.barrier_values, result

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
        flat = self._rate_aware.rows(barriers, ctx, u_prev)
        sizes = np.cumsum([0] + [b.size for b in barriers])
        return [flat[i:j] for i, j in zip(sizes[:-1], sizes[1:], strict=True)]

    def filter_barriers(self) -> list[Barrier]:
        """The tightened barriers the filter enforces, same names as the env's."""
        base = self.env.unwrapped
        key = [(tuple(c), r) for c, r in base.obstacles]
        if key != self._barrier_key:
            self._barriers = self._make_barriers(base)
            self._barrier_key = key
        return self._barriers

    def _make_barriers(self, base) -> list[Barrier]:
        t, g = self.tightening, self.gains
        out: list[Barrier] = [
            SphereObstacleBarrier(
                c, r, base.obstacle_margin + t["obstacle"], name=f"obstacle{i + 1}", gains=g
            )
            for i, (c, r) in enumerate(base.obstacles)
        ]
        limits = np.array(base.model.params.joint_limits, dtype=float)
        limits += np.array([t["joint_limits"], -t["joint_limits"]])
        out.append(
            ActuationIndexBarrier(base.model, base.sigma_min + t["actuation_index"], gains=g)
        )
        out.append(JointLimitBarriers(limits, gains=g))
        return out

    def _levels(self, barriers: list[Barrier], ctx, u_prev: np.ndarray) -> list[Level]:
        groups: list[list] = [[], []]
        for barrier, rows in zip(barriers, self.rows(ctx, u_prev), strict=True):
            group = 0 if isinstance(barrier, SphereObstacleBarrier) else 1
            groups[group].extend(rows)
        if self.mode == "single":
            return [Level((), tuple(groups[0] + groups[1]))]
        return [Level((), tuple(rows)) for rows in groups if rows]

    def _hierarchy(self, levels: list[Level], base) -> HierarchicalQP:
        shapes = tuple(LevelShape.of(level) for level in levels)
        if self._qp is None or shapes != self._shapes:
            self._qp = HierarchicalQP(
                self.m, shapes, base.input_limit, base.du_max, backend=self.backend
            )
            self._shapes = shapes
        return self._qp

    def _reset_summary(self) -> None:
        self._n = self._n_int = self._n_viol = self._n_fallback = 0
        self._min_h = np.inf
        self._solve_time = 0.0

    def _update_summary(self, safety: dict[str, Any], info: dict[str, Any]) -> None:
        self._n += 1
        self._n_int += int(safety["intervened"])
        self._n_viol += int(info.get("cost", 0.0) > 0)
        self._n_fallback += int(safety["fallback_rung"] > 0)
        self._min_h = min(self._min_h, safety["min_barrier"], info.get("min_barrier", np.inf))
        self._solve_time += safety["solve_time_s"]

    def episode_summary(self) -> dict[str, float]:
        """Steps, intervention rate, minimum h, violations and fallbacks so far this episode."""
        n = max(self._n, 1)
        return {
            "steps": self._n,
            "interventions": self._n_int,
            "intervention_rate": self._n_int / n,
            "min_barrier": float(self._min_h),
            "violations": self._n_viol,
            "fallbacks": self._n_fallback,
            "mean_solve_time_s": self._solve_time / n,
        }

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_qp"] = None  # the solver objects are rebuilt on the next step
        state["_shapes"] = ()
        return state
