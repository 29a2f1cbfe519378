"""Controllers for spinning sails and the closed loop that runs them against any plant.

Pipeline position: plant or reduced model -> linearization about the spinning
relative equilibrium (:mod:`.linear`) -> controllers (:mod:`.nutation`,
:mod:`.mpc_linear`, :mod:`.nmpc`, :mod:`.nmpc_rti`) with an estimator (:mod:`.estimation`) ->
closed loop against the full plant (:mod:`.closed_loop`) -> controller files
(:mod:`.controller_file`) -> design job
(:mod:`.design`, ``sailctrl design CONTROLLER_FILE --out DIR``).

Every controller reads the hub sensors (``q0..q3``, ``wx, wy, wz``) and drives
the hub torques (``tx, ty, tz``), so it runs against any plant exposing those labels.
"""

from .base import HUB_SENSORS, HUB_TORQUES, Controller
from .closed_loop import Actuators, ClosedLoopResult, Sensors, run_closed_loop
from .estimation import KalmanFilter, design_kalman
from .linear import SpinLinearization, spin_linearization
from .mpc_linear import LinearMPC
from .nutation import LQRNutation, RateFeedback
from .nmpc import NonlinearMPC
from .nmpc_rti import RealTimeIterationMPC

__all__ = ["Controller", "HUB_SENSORS", "HUB_TORQUES", "Actuators", "Sensors",
           "ClosedLoopResult", "run_closed_loop", "KalmanFilter", "design_kalman",
           "SpinLinearization", "spin_linearization", "LinearMPC", "LQRNutation",
           "RateFeedback", "NonlinearMPC", "RealTimeIterationMPC", "design_job", "load_controller"]


def __getattr__(name):  # the design job imports plots and model files: load it lazily
    if name in ("design_job", "load_controller"):
        from . import design
        return getattr(design, name)
    raise AttributeError(name)
