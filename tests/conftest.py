"""Shared fixtures: the two reference vehicles, seeded generators and random states."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from aiauv_gym.model import AIAUV, VehicleParams

#: The vehicles every model invariant runs on: the default 8-joint Eelume and the 3-link one.
VEHICLES: dict[str, Callable[..., VehicleParams]] = {
    "eelume": VehicleParams.eelume,
    "three_link": VehicleParams.three_link,
}


@pytest.fixture(scope="session")
def default_model() -> AIAUV:
    """The default 9-link, 8-joint vehicle with every hydrodynamic term on."""
    return AIAUV(VehicleParams.eelume())


@pytest.fixture(scope="session")
def three_link_model() -> AIAUV:
    """The small 3-link, 2-joint vehicle."""
    return AIAUV(VehicleParams.three_link())


@pytest.fixture(params=list(VEHICLES), scope="session")
def vehicle(request: pytest.FixtureRequest) -> str:
    """Name of the vehicle an invariant test runs on (parametrised over both)."""
    return request.param


@pytest.fixture(scope="session")
def vehicle_params(vehicle: str) -> VehicleParams:
    """Default parameters of the parametrised vehicle."""
    return VEHICLES[vehicle]()


@pytest.fixture(scope="session")
def make_model(vehicle: str) -> Callable[..., AIAUV]:
    """Factory ``make_model(max_substep=..., integrator=..., **param_changes)`` for ``vehicle``."""

    def make(max_substep: float = 0.01, integrator: str = "rk4", **changes: object) -> AIAUV:
        return AIAUV(VEHICLES[vehicle](**changes), integrator=integrator, max_substep=max_substep)

    return make


@pytest.fixture(scope="session")
def model(make_model: Callable[..., AIAUV]) -> AIAUV:
    """The parametrised vehicle with default parameters (every term on)."""
    return make_model()


@pytest.fixture
def rng(request: pytest.FixtureRequest) -> np.random.Generator:
    """A generator seeded from the test's name, so every test is reproducible on its own."""
    seed = sum(request.node.name.encode()) + 12345
    return np.random.default_rng(seed)


def _random_state(
    model: AIAUV,
    rng: np.random.Generator,
    speed: float = 0.3,
    joint_fraction: float = 0.9,
) -> np.ndarray:
    """A random state: position in a 2 m box, uniform attitude, joints inside their limits.

    ``speed`` scales the base twist [m/s], [rad/s] and the joint rates [rad/s].
    """
    limits = model.params.joint_limits
    theta = rng.uniform(joint_fraction * limits[:, 0], joint_fraction * limits[:, 1])
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    zeta = speed * rng.uniform(-1.0, 1.0, size=model.n_dof)
    return model.initial_state(p=rng.uniform(-2.0, 2.0, 3), q=q, theta=theta, zeta=zeta)


@pytest.fixture
def random_state() -> Callable[..., np.ndarray]:
    """Factory ``random_state(model, rng, speed=0.3, joint_fraction=0.9)`` of random states."""
    return _random_state
