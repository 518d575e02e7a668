"""The fast tier's audit (fast_tier.py), run on a suite of its own in a subprocess: an unmarked test
that steps MJX fails, in its body or in a fixture, and a test with the slow mark steps as usual."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

TESTS = Path(__file__).resolve().parent

CONFTEST = f"""
import sys
sys.path.insert(0, {str(TESTS)!r})
from fast_tier import audit_mjx_physics, pytest_runtest_protocol  # noqa: F401
audit_mjx_physics()
"""

SUITE = """
import jax
import mujoco
import pytest
from mujoco import mjx

XML = "<mujoco><worldbody><body><freejoint/><geom size='0.1'/></body></worldbody></mujoco>"


def step_once():
    model = mjx.put_model(mujoco.MjModel.from_xml_string(XML))
    return jax.jit(mjx.step)(model, mjx.make_data(model))


@pytest.fixture(scope="module")
def stepped():
    return step_once()


def test_unmarked_body():
    step_once()


def test_unmarked_fixture(stepped):
    assert stepped is not None


@pytest.mark.slow
def test_marked():
    assert step_once().time > 0


def test_unmarked_without_mjx():
    assert mjx.step.audited
"""


def test_an_unmarked_test_that_steps_mjx_fails_and_a_marked_one_runs(tmp_path):
    (tmp_path / "conftest.py").write_text(CONFTEST)
    (tmp_path / "test_suite.py").write_text(textwrap.dedent(SUITE))
    run = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-o", "markers=slow: x",
                          "-rA", "-q", str(tmp_path)], cwd=tmp_path, capture_output=True, text=True,
                         timeout=300, env={**os.environ, "COLUMNS": "1000"})  # whole summary lines
    out = run.stdout
    assert "FAILED test_suite.py::test_unmarked_body - RuntimeError: test_suite.py::test_unmarked_body " \
           "runs MJX physics (mujoco.mjx.step) without @pytest.mark.slow" in out, out
    assert "ERROR test_suite.py::test_unmarked_fixture - RuntimeError: " \
           "test_suite.py::test_unmarked_fixture runs MJX physics" in out, out
    assert "PASSED test_suite.py::test_marked" in out, out
    assert "PASSED test_suite.py::test_unmarked_without_mjx" in out, out
    assert run.returncode == 1
