"""Shared fixtures of the sim tests: one scene per session (it is built once and reset)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from sim import Demonstration, ThrowScene, load_demonstration
from sim.demonstration import CENTRE_PATH, explore


@pytest.fixture(scope="session")
def scene() -> Iterator[ThrowScene]:
    with ThrowScene() as s:
        yield s


@pytest.fixture(scope="session")
def demo() -> Demonstration:
    """The short throw (1.99 m), what ``load_demonstration()`` gives."""
    return load_demonstration()


@pytest.fixture(scope="session")
def centre() -> Demonstration:
    """The centre throw (3.2 m), the shipped ``demonstration_centre.csv``."""
    return load_demonstration(CENTRE_PATH)


@pytest.fixture(scope="session")
def explored(demo: Demonstration) -> list[Demonstration]:
    """20 throws around the demonstration (smooth joint-space offsets, fixed seed)."""
    return explore(demo, 20, seed=3)
