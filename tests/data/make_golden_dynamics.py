"""Golden dynamics of the still-water model, written with aiauv_gym at aff9288.

That commit predates the ocean current; ``tests/test_model_current.py`` checks that
the model with a zero current reproduces these trajectories bit for bit. Run:
``python tests/data/make_golden_dynamics.py tests/data/golden_dynamics_v0.npz``
(only with that commit checked out: rerunning it on later code proves nothing).
"""

import sys

import numpy as np

from aiauv_gym.model import AIAUV, VehicleParams

out = {}
for name, make in (("eelume", VehicleParams.eelume), ("three_link", VehicleParams.three_link)):
    for variant, kw in (("full", {}), ("no_restoring", {"restoring": False})):
        model = AIAUV(make(**kw), max_substep=0.025)
        rng = np.random.default_rng(20261215)
        lim = model.params.joint_limits
        theta = rng.uniform(0.8 * lim[:, 0], 0.8 * lim[:, 1])
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        zeta = 0.4 * rng.uniform(-1, 1, model.n_dof)
        x0 = model.initial_state(p=rng.uniform(-2, 2, 3), q=q, theta=theta, zeta=zeta)
        us = rng.uniform(-20, 20, (40, model.n_inputs))
        xs = [x0]
        for u in us:
            xs.append(model.step(xs[-1], u, 0.1))
        key = f"{name}_{variant}"
        out[key + "_x0"] = x0
        out[key + "_u"] = us
        out[key + "_traj"] = np.array(xs)
        out[key + "_xdot"] = model.dynamics(x0, us[0])
        out[key + "_bias"] = model.terms(x0).bias
np.savez_compressed(sys.argv[1], **out)
print(sorted(out))
