"""pytest plugin for tests/test_control_suite.py: replaces python-control's Riccati, LQR and
LQE functions by quadrs' before python-control's own test modules import them, and reports
how often each replacement was called."""

import collections
import functools

import control
import control.matlab
import control.mateqn
import control.statefbk
import control.stochsys

import quadrs

NAMES = ("care", "dare", "lqr", "dlqr", "lqe", "dlqe")
CALLS: "collections.Counter[str]" = collections.Counter()


def _counted(name):
    target = getattr(quadrs, name)

    @functools.wraps(target)
    def call(*args, **kwargs):
        CALLS[name] += 1
        return target(*args, **kwargs)

    return call


_REPLACEMENTS = {name: _counted(name) for name in NAMES}
for _module in (control, control.mateqn, control.statefbk, control.stochsys, control.matlab):
    for _name, _fn in _REPLACEMENTS.items():
        if hasattr(_module, _name):
            setattr(_module, _name, _fn)


def pytest_report_header(config):
    return "quadrs substituted for control." + ", control.".join(NAMES)


def pytest_terminal_summary(terminalreporter):
    terminalreporter.write_line(
        "quadrs calls: " + " ".join(f"{n}={CALLS[n]}" for n in NAMES))
