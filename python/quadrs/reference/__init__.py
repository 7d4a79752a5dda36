"""Plain NumPy reference implementation of quadrs.

This package is the *independent* reference that every result of the Rust core is compared
against. It is written for clarity, not speed: single runs are plain Python loops over time;
batch functions are vectorised over runs (axis 0) with NumPy and loop over time in Python.
They are the "vectorized NumPy" baselines of the benchmarks.

It depends on NumPy and ``scipy.linalg.expm`` only and imports nothing else from ``quadrs``
(its modules import each other by relative imports only), so it works when the Rust extension
is not built: tests load it straight from its path (``tests/test_reference.py``).

Every public name is importable from the package itself (``quadrs.reference.nl_rk4``); the
modules, one concern each:

* ``params``: reading a ``p`` argument, :func:`mixer`, :func:`hover_force`, per-run parameter
  arrays (:func:`vehicle_arrays`).
* ``linear``: the 3DOF and 6DOF models, :func:`discretize`, :func:`rk4_transition`,
  :func:`dsim`, :func:`outputs`, :func:`rk4`, the batch functions.
* ``nonlinear``: rotation and Euler-rate matrices, :func:`clip_forces`, the Newton-Euler
  derivative, :func:`nl_rk4`, :func:`nl_propagate`, :func:`nl_jacobian`.
* ``loop``: :func:`closed_loop`, :func:`closed_loop_final`.
* ``mc``: :func:`montecarlo`.
* ``effects``: the vehicle effects of ``docs/effects.md`` (motors, drag, wind): drag and motor
  pieces, gusts, Dryden turbulence (:func:`wind_series`), and the effects code paths of the
  functions above. Its public names are importable from the package too but are listed in
  ``effects.__all__``, not in the package's ``__all__`` (which stays the rigid body's).
* ``trajectory``: flat-output references (:class:`MinimumSnap`, :class:`Circle`,
  :class:`Lissajous`, :class:`Hover`, :class:`Series`), each with ``evaluate(t)`` ->
  :class:`FlatOutput`.
* ``flatness``: :func:`flat_to_state`, the differential-flatness map (state, wrench, attitude
  from the flat outputs, with optional rotor drag).

  Like the effects module, these two list their public names in their own ``__all__`` (the
  package re-exports them) but not in the package's ``__all__``.
* ``_common``: private helpers shared by the modules above.

Conventions (the README's "Conventions" section)
------------------------------------------------
* NED frame (z down), ZYX Euler angles, body-to-world rotation ``R = Rz(psi) Ry(theta) Rx(phi)``,
  thrust along body ``-z``.
* "+" layout: rotor 1 front (+x), 2 left (-y), 3 rear (-x), 4 right (+y); "x" layout: the "+"
  layout turned 45 degrees to the right, each rotor at ``a = d / sqrt(2)`` from both axes.
* 3DOF: ``x = [phi, theta, psi, phi', theta', psi']``, ``u = [F1..F4]``, ``y = [phi, theta, psi]``.
* 6DOF: ``x = [x, y, z, x', y', z', phi, theta, psi, phi', theta', psi']``,
  ``u = [U1, U2, U3, U4] = [T - m g, tau_x, tau_y, tau_z]``, ``y = [x, y, z, phi, theta, psi]``.
* Nonlinear model: the same 12 states except that the last three are body rates ``[p, q, r]``.
* Arrays: time along axis 0, a batch of runs before it: one run ``(T+1, n)``, a batch
  ``(N, T+1, n)``; inputs ``(T, m)`` shared by all runs or ``(N, T, m)``; outputs
  ``y[k] = C x[k] + D u[k]`` for ``k = 0 .. T-1``.

Parameters
----------
Every ``p`` argument is any object with the attributes (or a mapping with the keys)
``mass, arm, inertia (3 values), yaw_coeff, g, max_rotor_force (float or None), layout``
(``"plus"`` or ``"x"``), e.g. a ``types.SimpleNamespace``.

Functions that simulate the *nonlinear* vehicle or a *closed loop* also accept per-run
parameters: any of ``mass (N,)``, ``arm (N,)``, ``yaw_coeff (N,)``, ``g (N,)``,
``max_rotor_force (N,)`` and ``inertia (N, 3)`` may be arrays with one entry per run
(see :func:`vehicle_arrays`). ``max_rotor_force`` of ``None`` or ``inf`` means "no upper limit".

Vehicle effects (``docs/effects.md``): ``p`` may also carry ``motor_tau`` (s), ``drag``
(3 values, N s/m), ``drag_quadratic`` (kg/m) and ``angular_drag`` (3 values, N m s/rad), absent
meaning 0 (off), per run ``(N,)`` / ``(N, 3)``; the nonlinear, closed-loop and Monte Carlo
functions take a ``wind=`` air-velocity series. When none of these is given the functions run
exactly the code they ran before the effects existed.

Floating-point warnings
-----------------------
The nonlinear functions, the closed loop and the Monte Carlo reference run under
``np.errstate(all="ignore")``: near theta = +-pi/2 the Euler-rate kinematics
(``tan theta``, ``1 / cos theta``) become huge and a diverging run may overflow to ``inf`` / ``nan``.
The reference does *not* detect this (the Rust core does); it returns whatever IEEE arithmetic
produces, silently. Only :func:`montecarlo` with ``envelope=...`` freezes such runs.
"""

# Private, re-exported as before the split (the tests build a wrench RK4 from it).
from ._common import _rk4_step as _rk4_step

# The effects module's public names (listed in effects.__all__, not in __all__ below).
from .effects import FOOT as FOOT
from .effects import INTENSITY_W20_KNOTS as INTENSITY_W20_KNOTS
from .effects import KNOT as KNOT
from .effects import DrydenFilter as DrydenFilter
from .effects import drag_wrench as drag_wrench
from .effects import dryden_filter as dryden_filter
from .effects import dryden_low_altitude as dryden_low_altitude
from .effects import dryden_psd as dryden_psd
from .effects import dryden_turbulence as dryden_turbulence
from .effects import gust_velocity as gust_velocity
from .effects import linear_drag as linear_drag
from .effects import motor_response as motor_response
from .effects import wind_series as wind_series

# The estimation module's public names (listed in estimation.__all__).
from .estimation import ekf_closed_loop as ekf_closed_loop
from .estimation import lqg_closed_loop as lqg_closed_loop
from .estimation import nees as nees
from .estimation import normals_needed as normals_needed
from .estimation import rigid_jacobian as rigid_jacobian
from .flatness import FlatState as FlatState
from .flatness import flat_to_state as flat_to_state
from .linear import (
    discretize,
    dsim,
    dsim_batch,
    model_3dof,
    model_6dof,
    outputs,
    propagate_batch,
    propagate_batch_closed,
    rk4,
    rk4_transition,
)
from .loop import ClosedLoopResult, closed_loop, closed_loop_final
from .mc import MonteCarloResult, montecarlo
from .nonlinear import (
    clip_forces,
    euler_rate_matrix,
    nl_derivative,
    nl_derivative_wrench,
    nl_jacobian,
    nl_propagate,
    nl_rk4,
    rotation_matrix,
)
from .params import EFFECT_FIELDS as EFFECT_FIELDS  # not in __all__ (see the effects module)
from .params import VehicleArrays as VehicleArrays  # public class, not in __all__ (as before the split)
from .params import hover_force, mixer, vehicle_arrays
from .trajectory import Circle as Circle
from .trajectory import FlatOutput as FlatOutput
from .trajectory import Hover as Hover
from .trajectory import Lissajous as Lissajous
from .trajectory import MinimumSnap as MinimumSnap
from .trajectory import Series as Series

__all__ = [
    "mixer",
    "hover_force",
    "model_3dof",
    "model_6dof",
    "discretize",
    "rk4_transition",
    "dsim",
    "outputs",
    "rk4",
    "dsim_batch",
    "propagate_batch",
    "propagate_batch_closed",
    "vehicle_arrays",
    "rotation_matrix",
    "euler_rate_matrix",
    "clip_forces",
    "nl_derivative",
    "nl_derivative_wrench",
    "nl_rk4",
    "nl_propagate",
    "nl_jacobian",
    "ClosedLoopResult",
    "closed_loop",
    "closed_loop_final",
    "MonteCarloResult",
    "montecarlo",
]
