import numpy as np
import pytest

from cathsense.robot import load_robot


@pytest.fixture(scope="session")
def robot3():
    return load_robot("article-3unit")


@pytest.fixture(scope="session")
def robot1():
    return load_robot("article-1unit")


def random_q(rng, robot, beta_min=0.05, beta_frac=0.9):
    n = robot.n_units
    q = np.empty((n, 2))
    q[:, 0] = rng.uniform(-np.pi, np.pi, n)
    q[:, 1] = rng.uniform(beta_min, beta_frac * robot.beta_max)
    return q
