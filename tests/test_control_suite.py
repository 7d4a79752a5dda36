"""python-control's own LQR / DLQR / CARE / DARE / LQE test cases, run against quadrs.

The installed python-control wheel ships its test suite (``control/tests/``). This test runs
the Riccati, LQR and LQE test modules of that suite in a subprocess with the plugin
``tests/_control_substitute.py``, which replaces ``control.care``, ``dare``, ``lqr``,
``dlqr``, ``lqe`` and ``dlqe`` (in every python-control module that holds them) by quadrs'
functions before the test modules import them. Every selected test must pass, and every
replacement must have been called.

Deselected, because quadrs does more than python-control there (both are covered in
tests/test_control_compat.py):

* ``stochsys_test.py::test_lqe_call_format``: it expects ``lqe(sys, QN, RN, NN)`` to raise
  ``ControlNotImplemented``; quadrs solves with the cross covariance ``NN``.
* ``statefbk_test.py::TestStatefbk::test_care`` of python-control 0.10 (not parametrized by
  ``method``): without slycot it expects ``care(..., stabilizing=False)`` with the default
  method to raise; quadrs solves for the anti-stabilizing solution, as python-control does
  with slycot. (Newer python-control passes ``method="scipy"`` there, which quadrs refuses
  the same way: that version of the test runs.)
"""

import os
import re
import subprocess
import sys

import pytest

control = pytest.importorskip("control")

SUITE_DIR = os.path.join(os.path.dirname(control.__file__), "tests")
HERE = os.path.dirname(os.path.abspath(__file__))

SELECTED = [
    "mateqn_test.py",
    "statefbk_test.py",
    "stochsys_test.py",
    "matlab_test.py::TestMatlab::testLQR",
    "optimal_test.py::test_continuous_lqr",
    "optimal_test.py::test_discrete_lqr",
    "kwargs_test.py::test_unrecognized_kwargs",
]
DESELECTED = [
    "stochsys_test.py::test_lqe_call_format",
]


@pytest.mark.skipif(not os.path.isfile(os.path.join(SUITE_DIR, "mateqn_test.py")),
                    reason="this python-control installation has no test suite")
def test_python_control_suite_passes_with_quadrs(tmp_path):
    args = [os.path.join(SUITE_DIR, s) for s in SELECTED]
    deselect = list(DESELECTED)  # node ids, relative to the suite (the rootdir)
    if "method" not in _test_care_source():
        deselect.append("statefbk_test.py::TestStatefbk::test_care")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([HERE, os.environ.get("PYTHONPATH", "")]),
               MPLBACKEND="Agg")
    cmd = [sys.executable, "-m", "pytest", "-p", "_control_substitute", "-p", "no:cacheprovider",
           "-q", "-rfE", f"--rootdir={SUITE_DIR}", "-k", "not kwargs_test or lqr or lqe",
           *args, *[f"--deselect={d}" for d in deselect]]
    out = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=1800,
                         stdin=subprocess.DEVNULL)
    text = out.stdout + out.stderr
    assert "quadrs calls:" in text, text[-3000:]  # the plugin was loaded
    assert out.returncode == 0, text[-6000:]
    summary = re.search(r"(\d+) passed", text)
    assert summary is not None and int(summary.group(1)) >= 80, text[-3000:]
    assert not re.search(r"\d+ (failed|error)", text), text[-3000:]
    calls = dict(re.findall(r"(\w+)=(\d+)", re.search(r"quadrs calls: (.*)", text).group(1)))
    for name in ("care", "dare", "lqr", "dlqr", "lqe", "dlqe"):
        assert int(calls[name]) > 0, f"control.{name} was never called: {calls}"


def _test_care_source() -> str:
    """The source of python-control's TestStatefbk.test_care (its signature tells the version)."""
    with open(os.path.join(SUITE_DIR, "statefbk_test.py"), encoding="utf-8") as f:
        src = f.read()
    match = re.search(r"def test_care\(self[^)]*\)", src)
    return match.group(0) if match else ""
