"""Shared simulated sessions for the report tests: made once per test run."""

from pathlib import Path

import pytest

from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session


@pytest.fixture(scope="session")
def rendered_session(tmp_path_factory) -> Path:
    """A small rendered session (3 groups, 1 measure triple) with truth.json."""
    out = tmp_path_factory.mktemp("rendered") / "session"
    simulate_session(SimConfig(groups=3, measure_triples=1, seed=11), out)
    return out


@pytest.fixture(scope="session")
def poses_session(tmp_path_factory) -> Path:
    """A session of board poses only (4 groups, no images, no measure triples)."""
    out = tmp_path_factory.mktemp("poses") / "s"
    simulate_session(SimConfig(groups=4, poses_only=True, measure_triples=0, seed=5), out)
    return out


@pytest.fixture(scope="session")
def demo_report(rendered_session) -> str:
    """The report of :func:`rendered_session` with every available method."""
    from mmv.eval.report import build_report

    return build_report(rendered_session)
