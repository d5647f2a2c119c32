"""Shared fixtures of the simulator tests."""

from __future__ import annotations

import pytest

from cathsense.robot import Robot, load_robot


@pytest.fixture(scope="session")
def robot1() -> Robot:
    return load_robot("article-1unit")


@pytest.fixture(scope="session")
def robot3() -> Robot:
    return load_robot("article-3unit")
