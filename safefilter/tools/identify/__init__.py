"""Identify the ego plant ``(tau, k)`` from a recorded run: ``safefilter identify``.

The plant is ``v' = (k*u - v)/tau`` driven by a command held over each tick
(zero-order hold). Sampled at the command ticks it is exactly

    v_{k+1} = a*v_k + b*u_k,    a = exp(-dt/tau),  b = k*(1 - a)

(docs/design.md, section 6.1), so a run gives one linear
equation in ``theta = (a, b)`` per tick and the plant comes back as
``tau = -dt/ln(a)``, ``k = b/(1 - a)``. Two answers are computed from the
same triples ``(v_k, u_k, v_{k+1})``:

* **least squares** ``theta_hat = argmin sum (v_{k+1} - a v_k - b u_k)^2``
  with the usual covariance ``s^2 (X^T X)^-1``. The 95% interval of ``a``
  (Student t, ``n - 2`` degrees of freedom) maps to the interval of ``tau``
  exactly (``tau`` is increasing in ``a``); the interval of the ratio ``k``
  is Fieller's (the set of ``k`` for which ``b - k (1 - a) = 0`` is not
  rejected at 5%), exact under Gaussian residuals and unbounded when ``1 - a``
  is not significantly nonzero. The regressor ``v_k`` is measured with noise
  too, which biases ``a`` towards 0 by about ``a * var(noise)/var(v)``
  (errors in variables): negligible for odometry noise of millimetres per
  second on a run that changes its speed by decimetres per second.
* **set membership** for a noise bound ``W`` (``|measured v - true v| <= W``
  on every sample): every triple confines ``theta`` to the slab
  ``|v_{k+1} - a v_k - b u_k| <= (1 + a) W``; their intersection with the
  prior box (``tau`` and ``k`` ranges, a quadrilateral in ``theta``) is a
  convex polygon that holds the true plant whenever the bound holds. Its
  bounding box in ``(tau, k)`` is what the ``robust`` mode needs. An empty
  polygon means the data falsify the model for that bound.

Input: a rosbag2 bag (MCAP or sqlite3, read with ``rosbags``) with the ego
odometry (``nav_msgs/msg/Odometry``, ``twist.twist.linear.x``) and the
commands (``geometry_msgs/msg/Twist``, ``linear.x``), or a ``limo-sim``
``.npz`` log (``log_path``; its measured speeds ``v_meas`` when it has them).
Bag data are resampled to the command ticks: the speed at each command's time
by linear interpolation of the odometry, the command held until the next one.

Modules: :mod:`~safefilter.tools.identify.data` (reading and resampling to the
command ticks), :mod:`~safefilter.tools.identify.fit` (least squares, intervals, the
set-membership box through :mod:`safefilter.cruise.estimation`),
:mod:`~safefilter.tools.identify.report` (printout, parameters file, figure, CLI).

Output: the estimates and intervals on stdout, ``DIR/identified.yaml`` (the
node's ``tau, k, tau_lo, tau_hi, k_lo, k_hi`` in the ``--params-file`` form of
``config/limo.yaml``) and ``DIR/identification.png`` (measured vs one-step
predicted speed, and the residuals against the noise slab).
"""

from safefilter.tools.identify.data import (
    DEFAULT_PRIOR,
    MIN_SAMPLES,
    IdentificationError,
    Run,
    load_bag,
    load_npz,
    load_run,
    resample,
)
from safefilter.tools.identify.fit import Identification, identify, membership_box
from safefilter.tools.identify.report import main, plot_identification, report, write_params_yaml

__all__ = [
    "DEFAULT_PRIOR",
    "MIN_SAMPLES",
    "Identification",
    "IdentificationError",
    "Run",
    "identify",
    "load_bag",
    "load_npz",
    "load_run",
    "main",
    "membership_box",
    "plot_identification",
    "report",
    "resample",
    "write_params_yaml",
]
