"""Eigenvalues of the objective Hessian A^T A at the scenario start, before and after conditioning.

    python scripts/objective_spectrum.py

Prints the 15 eigenvalues of ``A^T A`` (the four stacked tasks of (5.79)) at the
packaged start, the share of thruster inputs in each eigenvector, the component of
the eigenvectors in the null space of B, and the eigenvalues after each
conditioning of :mod:`aiauv_gym.control.conditioning` (docs/controller.md, choice 1).
"""

from __future__ import annotations

import numpy as np

from aiauv_gym.control.conditioning import CONDITIONINGS, condition_objective, internal_force_basis
from aiauv_gym.control.context import build_context
from aiauv_gym.model import AIAUV
from aiauv_gym.scenario import ScenarioConfig
from aiauv_gym.scenario.runner import make_controller


def main() -> None:
    """Print the spectra."""
    cfg = ScenarioConfig.load()
    model = AIAUV(integrator=cfg.integrator, max_substep=cfg.max_substep)
    ctrl = make_controller("n_task", model, cfg)
    x = cfg.initial_vector(model)
    ctx = build_context(model, x)
    ctrl.task("base_position").set_reference(x[:3])
    ios = [t.io_terms(ctx) for t in ctrl.tasks]
    A = np.vstack([io.A for io in ios])
    H = A.T @ A
    w, v = np.linalg.eigh(H)
    p = model.n_thrusters
    null = internal_force_basis(ctx.terms.B)
    np.set_printoptions(precision=3, linewidth=110)
    print("eigenvalues of A^T A at the start:", w)
    print("thrust share of each eigenvector ||v_t||^2:", np.sum(v[:p] ** 2, axis=0))
    print("component along null(B) |n^T v|:", np.abs(null.T @ v).max(axis=0))
    for mode in CONDITIONINGS:
        kappa = 0.1 if mode == "jacobi" else 1e-4
        wc = np.linalg.eigvalsh(condition_objective(H, mode, kappa, ctx.terms.B))
        cond = wc[-1] / max(wc[0], 1e-300)
        print(f"{mode:>15} (kappa {kappa:g}): min {wc[0]:.3e}, condition number {cond:.3e}")


if __name__ == "__main__":
    main()
