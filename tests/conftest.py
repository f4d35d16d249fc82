from __future__ import annotations

import numpy as np
import pytest

from ftcollect.robots import Hole, Plate, RobotModel, SceneConfig

SCENES = {
    "sphere": SceneConfig(tool="sphere50"),
    "sphere_plate": SceneConfig(tool="sphere50", plate=Plate()),
    "pin_hole": SceneConfig(tool="pin20", plate=Plate(pos=(0.45, -0.2, 0.01)),
                            holes=(Hole(pos=(0.45, 0.2, 0.025)),)),
    "sensor_only": SceneConfig(tool=None),
    "no_sensor": SceneConfig(tool="sphere50", ft_sensor=False),
}


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--seed-offset", type=int, default=0,
                     help="added to the seeds of the recipe tests: run them on other trajectories")


@pytest.fixture(scope="session")
def seed_offset(request: pytest.FixtureRequest) -> int:
    return int(request.config.getoption("--seed-offset"))


@pytest.fixture(scope="session")
def models() -> dict[str, RobotModel]:
    return {name: RobotModel.load(cfg) for name, cfg in SCENES.items()}


@pytest.fixture(scope="session")
def sphere(models) -> RobotModel:
    return models["sphere"]


def random_configurations(model: RobotModel, n: int, seed: int) -> np.ndarray:
    lo, hi = model.position_limits.T
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, model.nq))
