"""Test configuration: the deep tier (``@pytest.mark.slow``) runs only with ``--runslow``;
hypothesis profiles ``ci`` (the default: derandomised, bounded, no example database) and
``thorough`` (``HYPOTHESIS_PROFILE=thorough``: thousands of examples); ``deep`` is an alias of
``thorough``."""

from __future__ import annotations

import os

import matplotlib
import pytest
from hypothesis import HealthCheck, settings

from tests.paths import DATA

matplotlib.use("Agg")

settings.register_profile("ci", max_examples=40, deadline=None, derandomize=True,
                          database=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("thorough", max_examples=2000, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("deep", parent=settings.get_profile("thorough"))
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="session")
def toy():  # noqa: ANN201
    """``(scenario, problem, design)`` of ``tests/data/toy-certified.toml``: a certified design
    whose closed loop solves OCPs (the evidence and property suites run on it)."""

    from stmpc_verify.core.problem import build
    from stmpc_verify.core.scenario import load_scenario
    from stmpc_verify.offline.design import design_from_scenario

    sc = load_scenario(DATA / "toy-certified.toml")
    pb = build(sc)
    return sc, pb, design_from_scenario(pb)


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--runslow", action="store_true", default=False,
                     help="run the deep tier (tests marked slow)")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if config.getoption("--runslow"):
        return
    skip = pytest.mark.skip(reason="deep tier: run with --runslow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
