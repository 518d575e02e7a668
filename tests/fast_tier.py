"""The fast tier's audit: a test that runs MJX physics carries ``@pytest.mark.slow``.

Tracing or running ``mujoco.mjx.step`` compiles for seconds to tens of seconds on a 2-core CPU, the
cost that puts a test in the slow tier (CONTRIBUTING.md, "Tests"). conftest.py installs
``audit_mjx_physics`` for the whole session: while a test without the mark is set up, run or torn
down (its fixtures included), ``mujoco.mjx.step`` raises instead of stepping, naming the test and the
mark. The fast tier (``pytest -m "not slow"``) therefore stays free of MJX compiles by construction,
and .ci/run runs it as a session of its own so that a compile cached by a slow test cannot hide one.
A rule on what a test does, not a timing."""

from __future__ import annotations

import functools

import pytest
from mujoco import mjx

_running: list[pytest.Item] = []  # the test whose setup, call or teardown is under way (one at most)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None):
    """Hook (conftest.py re-exports it): remember which test is running."""
    _running.append(item)
    try:
        return (yield)
    finally:
        _running.remove(item)


def unmarked_test() -> pytest.Item | None:
    """The running test if it lacks the slow mark, else None."""
    if _running and _running[-1].get_closest_marker("slow") is None:
        return _running[-1]
    return None


def audit_mjx_physics() -> None:
    """Make ``mujoco.mjx.step`` refuse inside a test without the slow mark (idempotent)."""
    original = mjx.step
    if getattr(original, "audited", False):
        return

    @functools.wraps(original)
    def step(*args, **kwargs):
        item = unmarked_test()
        if item is not None:
            raise RuntimeError(f"{item.nodeid} runs MJX physics (mujoco.mjx.step) without "
                               "@pytest.mark.slow: mark it slow, or keep it off MJX (tests/fast_tier.py)")
        return original(*args, **kwargs)

    step.audited = True
    mjx.step = step
