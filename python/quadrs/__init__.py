"""quadrs: fast, exact simulation of quadcopter state-space models, with a Rust core.

Conventions (see the README): NED frame (z down), "+" rotor layout, ZYX Euler angles,
time on axis 0 with a batch of runs before it.
"""

from __future__ import annotations

from . import _core, paper, trajectory
from ._core import CancelToken, get_num_threads
from ._validate import FileFormatError
from .control import (
    ArgumentError,
    ClosedLoopResult,
    DimensionError,
    Envelope,
    SlycotError,
    bryson,
    care,
    closed_loop,
    closed_loop_poles,
    dare,
    default_weights,
    dlqe,
    dlqr,
    lqe,
    lqr,
)
from .estimation import ExtendedKalmanFilter, KalmanFilter, Sensors, kalman, lqg, period_model
from .mc_result import MonteCarloResult
from .montecarlo import LQR, Dispersion, Disturbance, InitialState, MonteCarlo
from .nonlinear import NonlinearQuad, NonlinearTrajectory, QuadrsWarning, linearize
from .params import PRESETS, QuadParams, presets
from .statespace import StateSpace, Trajectory, ctrb, model_3dof, model_6dof, obsv
from .stepper import Stepper
from .trajectory import Circle, Hover, Lissajous, MinimumSnap, Series
from .validity import ValidityResult, validity
from .wind import Dryden, Gust, Wind

__version__: str = _core.__version__


def set_num_threads(n: int) -> None:
    """Set the default number of worker threads for batch work (0: all cores).

    Results are bit-identical for any thread count.
    """
    from ._validate import count

    _core.set_num_threads(count("n", n, 0))


__all__ = [
    "Wind",
    "MinimumSnap",
    "Circle",
    "Lissajous",
    "Hover",
    "Series",
    "trajectory",
    "Dryden",
    "Gust",
    "ArgumentError",
    "LQR",
    "CancelToken",
    "PRESETS",
    "ClosedLoopResult",
    "DimensionError",
    "Dispersion",
    "Disturbance",
    "Envelope",
    "FileFormatError",
    "InitialState",
    "MonteCarlo",
    "MonteCarloResult",
    "NonlinearQuad",
    "NonlinearTrajectory",
    "QuadParams",
    "QuadrsWarning",
    "SlycotError",
    "StateSpace",
    "Stepper",
    "Trajectory",
    "ValidityResult",
    "__version__",
    "bryson",
    "care",
    "closed_loop",
    "closed_loop_poles",
    "ctrb",
    "dare",
    "default_weights",
    "dlqe",
    "KalmanFilter",
    "ExtendedKalmanFilter",
    "Sensors",
    "kalman",
    "lqg",
    "period_model",
    "dlqr",
    "get_num_threads",
    "linearize",
    "lqe",
    "lqr",
    "model_3dof",
    "model_6dof",
    "obsv",
    "paper",
    "presets",
    "set_num_threads",
    "validity",
]
