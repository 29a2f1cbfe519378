"""The controller interface: a sampled feedback law, ``y -> u`` every ``dt`` seconds.

A controller names the plant outputs it reads (``output_labels``, the sensor
channels, in order) and the plant inputs it drives (``input_labels``).  The
closed-loop harness (:mod:`sailctrl.control.closed_loop`) hands it the sensor
values in that order and maps its command back onto the plant's inputs, so
one controller runs against any plant exposing those labels.

Examples
--------
>>> import numpy as np
>>> class Zero(Controller):
...     def step(self, t, y):
...         return np.zeros(3)
>>> c = Zero(dt=1.0); c.reset(0.0, np.zeros(7)); c.step(1.0, np.zeros(7))
array([0., 0., 0.])
"""

from __future__ import annotations

import numpy as np

from ..errors import finite_number

__all__ = ["Controller", "HUB_SENSORS", "HUB_TORQUES"]

HUB_SENSORS = ("q0", "q1", "q2", "q3", "wx", "wy", "wz")
"""Hub attitude (star tracker: quaternion body -> inertial) and hub gyro rates (rad/s)."""
HUB_TORQUES = ("tx", "ty", "tz")
"""Hub torque in body axes, N m."""


class Controller:
    """Base class: override :meth:`step` (and :meth:`reset` if it has memory).

    Attributes
    ----------
    dt : float
        Sample time, s: ``step`` is called every ``dt`` and its command held.
    output_labels : tuple of str
        Sensor channels read, in the order of ``y`` in :meth:`step`.
    input_labels : tuple of str
        Plant inputs commanded, in the order of the returned ``u``.
    """

    output_labels = HUB_SENSORS
    input_labels = HUB_TORQUES

    def __init__(self, dt):
        self.dt = finite_number("dt", dt, minimum=0, strict=True)

    def reset(self, t0, y0):
        """Start (or restart) at time ``t0`` with the first sensor reading ``y0``."""

    def step(self, t, y):
        """Return the command ``u`` (shape ``(len(input_labels),)``) for the reading ``y``."""
        raise NotImplementedError

    def info(self):
        """A JSON-compatible dictionary of what the controller did (solve times, statuses...)."""
        return {}

    @staticmethod
    def _vec(y):
        return np.asarray(y, dtype=float).reshape(-1)
