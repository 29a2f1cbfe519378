"""Empirical gramians (Lall, Marsden & Glavaski) -- work in progress."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Gramians:
    """Result of :func:`empirical_gramians`.

    Attributes
    ----------
    wc, wo : ndarray (n, n)
        Empirical controllability and observability gramians.
    x_eq, u_eq : ndarray
        The operating point the perturbations were taken about.
    subspace : ndarray (n, k) or None
        Orthonormal basis the observability perturbations were restricted to.
    options : dict
        The options used (horizon, step, magnitudes, rotations, ...).
    status : int
        0 on success.
    message : str
    """

    wc: np.ndarray
    wo: np.ndarray
    x_eq: np.ndarray
    u_eq: np.ndarray
    subspace: np.ndarray | None = None
    options: dict = field(default_factory=dict)
    status: int = 0
    message: str = "ok"
    snapshots: np.ndarray | None = None
