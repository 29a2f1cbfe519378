"""Schema of structure files (``kind = "structure"``): every key, its type, range and unit.

See :mod:`sailctrl.fem.files` for the format and the cross-checks.
"""

from __future__ import annotations

import math

from ..modelfile import Field, TableList

__all__ = ["SCHEMA", "ELEMENT", "CONSTRAINT", "RIGID", "INPUT", "OUTPUT", "REDUCTION", "IMPULSE",
           "SIMULATION", "SRP", "TYPE_KEYS"]


def _nu(v):
    return None if -1.0 < v < 0.5 else f"must be in (-1, 0.5), got {v!r}"


def _fraction(v):
    return None if v <= 1.0 else f"must be in [0, 1] (a fraction of the light), got {v!r}"


def _real(c):
    """A finite int or float (not a bool)."""
    return isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)


def _unit3(v):
    if not (isinstance(v, list) and len(v) == 3 and all(_real(c) for c in v)):
        return f"must be a list of 3 finite numbers, got {v!r}"
    if not sum(c * c for c in v) > 0:
        return f"must be nonzero, got {v!r}"
    return None


SRP = {
    "enabled": Field(bool, default=False, doc="solar radiation pressure on the membrane"),
    "sun_direction": Field(list, default=[0.0, 0.0, 1.0], check=_unit3,
                           doc="direction of the sunlight (Sun -> sail), inertial"),
    "pressure": Field(float, default=4.56e-6, positive=True, doc="N/m2 (1 AU)"),
    "reflectivity": Field(float, default=0.91, nonnegative=True, check=_fraction, doc="r"),
    "specular": Field(float, default=0.94, nonnegative=True, check=_fraction,
                      doc="specular fraction s"),
    "B_front": Field(float, default=0.79, nonnegative=True, doc="Lambertian coefficient"),
    "B_back": Field(float, default=0.67, nonnegative=True, doc="Lambertian coefficient"),
    "emissivity_front": Field(float, default=0.025, nonnegative=True, check=_fraction,
                              doc="e_f"),
    "emissivity_back": Field(float, default=0.27, nonnegative=True, check=_fraction,
                             doc="e_b"),
}
"""Solar radiation pressure on a structure's membrane triangles (physics.md section 8, the
sail's kernel :func:`sailctrl.sail.srp.srp_triangle_force`; the sail adds its
reflectivity-control devices)."""


REDUCTION = {
    "t_final": Field(float, default=0.5, positive=True, doc="gramian horizon, s"),
    "dt": Field(float, default=1e-3, positive=True, doc="gramian sample step, s"),
    "magnitudes": Field(list, default=[1e-3], positive=True, doc="perturbation magnitudes"),
    "rotations": Field(str, default="pm", choices=("pm", "p"), doc="rotation set"),
    "order": Field(int, default=4, minimum=1, doc="default reduced order"),
    "compare_orders": Field(list, default=[], minimum=1,
                            doc="further orders the reduction job compares on held-out runs"),
    "membrane": Field(str, default="linear", choices=("linear", "relaxed", "nonlinear"),
                      doc="film-frame reduced models of hub plants: the membrane linearized "
                          "about the equilibrium, linearized plus the part of its cubic and "
                          "quartic energy the plant keeps (relaxed), or nonlinear and "
                          "hyper-reduced by ECSW (with solar pressure on)"),
    "tethers": Field(str, default="nonlinear", choices=("nonlinear", "linear"),
                     doc="film-frame reduced models of hub plants: the elements between hub "
                         "and film (center tethers) with their exact kernel, or linearized "
                         "about the equilibrium (for taut, pretensioned tethers)"),
    "damping": Field(str, default="linear", choices=("linear", "exact", "relaxed", "condensed"),
                     doc="film-frame reduced models: the damping of the linearized elements "
                         "(membrane; center tethers with tethers = \"linear\") about the "
                         "equilibrium (linear), on the exact strain rate of the model's "
                         "nodes (exact: the plant's dissipation, which for a flat film's "
                         "out-of-plane motion is of second order), or that with the "
                         "membrane's second-order rate relaxed by the least-dissipating "
                         "in-plane motion of the film (relaxed) or by the in-plane motion "
                         "that keeps it in elastic equilibrium (condensed)"),
    "input_shapes": Field(bool, default=False,
                          doc="film-frame reduced models: append to the balanced / POD shapes, "
                              "for each hub torque axis, the film's quasi-static deformation "
                              "under the inertial load of a unit angular acceleration about "
                              "it, hub held (its in-plane compliance under the torques)"),
    "manifold": Field(str, default="linear", choices=("linear", "quadratic"),
                      doc="film-frame reduced models of hub plants: the shapes on a linear "
                          "basis, or on a quadratic manifold fitted to the training runs "
                          "(second-order in-plane motion)"),
    "manifold_ridge": Field(float, default=1e-2, nonnegative=True,
                            doc="Tikhonov weight of the quadratic manifold's fit (relative "
                                "to the largest eigenvalue of its Gram matrix)"),
    "manifold_rank": Field(int, default=2, minimum=1,
                           doc="second-order shapes the quadratic manifold keeps"),
}
IMPULSE = {
    "time": Field(float, default=0.0, nonnegative=True, doc="impulse time, s"),
    "magnitude": Field(float, default=1e-3, positive=True, doc="impulse (N s or N m s)"),
    "t_start": Field(float, default=0.0, nonnegative=True, doc="plot window start, s"),
    "t_end": Field(float, default=0.5, positive=True, doc="plot window end, s"),
}
SIMULATION = {
    "dt": Field(float, default=1e-3, positive=True, doc="default sample step and (unless "
                "max_step) largest energy-momentum step, s; longer sample intervals are "
                "sub-stepped"),
    "t_final": Field(float, default=0.5, positive=True,
                     doc="the file's horizon, s (a record: `sailctrl simulate` takes "
                         "--t-final, the gramians [reduction] t_final)"),
    "tol": Field(float, default=1e-13, positive=True, doc="Newton tolerance (relative displacement)"),
    "max_step": Field(float, default=None, positive=True,
                      doc="largest energy-momentum step, s, when finer than dt (default dt)"),
}


def integration_step(sim):
    """The largest energy-momentum step of a validated ``[simulation]`` table:
    ``min(dt, max_step)`` (``dt`` when ``max_step`` is not given).  ``dt`` stays the default
    sample step; a sample interval longer than this step is sub-stepped."""
    step = sim.get("max_step")
    return float(sim["dt"]) if step is None else min(float(sim["dt"]), float(step))

ELEMENT = {
    "type": Field(str, choices=("truss", "cable", "membrane"), doc="element family"),
    "name": Field(str, default=None, doc="label used in messages"),
    "nodes": Field(list, doc="list of node-index pairs (truss, cable) or triples (membrane)"),
    "EA": Field(float, default=None, positive=True, doc="axial stiffness, N (truss, cable)"),
    "damping": Field(float, default=None, nonnegative=True,
                     doc="axial damping, N s/m (truss, cable); retardation time, s (membrane: "
                         "Kelvin-Voigt S_d = damping x diag(D_taut) E_dot - the taut plane-stress "
                         "moduli's diagonal E / (1 - nu^2) x (1, 1, (1 - nu) / 2) - "
                         "zero while slack)"),
    "rest_length": Field((float, list), default=None, positive=True,
                         doc="rest length(s), m; default the initial distance"),
    "mass_per_length": Field(float, default=None, nonnegative=True, doc="kg/m (truss, cable)"),
    "E": Field(float, default=None, positive=True, doc="Young's modulus, Pa (membrane)"),
    "nu": Field(float, default=None, check=_nu, doc="Poisson's ratio (membrane)"),
    "thickness": Field(float, default=None, positive=True, doc="m (membrane)"),
    "density": Field(float, default=None, nonnegative=True, doc="kg/m3 (membrane)"),
    "wrinkling": Field(bool, default=None, doc="tension-field model (membrane), default true"),
}
TYPE_KEYS = {
    "truss": ({"EA"}, {"damping", "rest_length", "mass_per_length"}),
    "cable": ({"EA"}, {"damping", "rest_length", "mass_per_length"}),
    "membrane": ({"E", "nu", "thickness"}, {"density", "wrinkling", "damping"}),
}
CONSTRAINT = {
    "type": Field(str, choices=("fixed", "pin", "rigid_link"), doc="penalty constraint"),
    "nodes": Field(list, doc="fixed: node indices; pin, rigid_link: node-index pairs"),
    "stiffness": Field(float, default=None, positive=True, doc="penalty stiffness, N/m"),
}
RIGID = {
    "name": Field(str, doc="body name (inputs refer to it)"),
    "centre": Field(list, doc="centre of mass, m (dim-vector)"),
    "mass": Field(float, positive=True, doc="kg"),
    "inertia": Field((float, list),
                     doc="kg m2: 2-D polar moment; 3-D principal moments or 3 x 3 tensor"),
    "radius": Field(float, default=None, positive=True, doc="cluster radius, m (default auto)"),
    "nodes": Field(list, default=[], doc="structure nodes bound rigidly to the body"),
    "fixed": Field(bool, default=False, doc="hold the body's centre in place (a pin in 2-D)"),
    "stiffness": Field(float, default=None, positive=True, doc="penalty stiffness, N/m"),
}
INPUT = {
    "name": Field(str, doc="input label"),
    "node": Field(int, default=None, minimum=0, doc="node of a force input"),
    "direction": Field(list, default=None, doc="force direction (dim-vector, nonzero; not "
                       "normalized: force = u * direction)"),
    "rigid": Field(str, default=None, doc="rigid body of a torque input"),
    "axis": Field(list, default=None, doc="torque axis, body frame (3-D; 2-D: about z)"),
}
OUTPUT = {
    "name": Field(str, doc="output label"),
    "node": Field(int, minimum=0, doc="node index"),
    "quantity": Field(str, default="position", choices=("position", "displacement", "velocity"),
                      doc="y = direction . (x | x - X | v) of the node"),
    "direction": Field(list, doc="dim-vector, nonzero; not normalized (y scales with its "
                       "length)"),
}

SCHEMA = {
    "kind": Field(str, choices=("structure",), doc="model family"),
    "name": Field(str, default="structure", doc="model name"),
    "description": Field(str, default="", doc="free text"),
    "dim": Field(int, choices=(2, 3), doc="spatial dimension"),
    "nodes": {
        "position": Field(list, doc="reference (stress-free) positions, m, one dim-vector per node"),
        "mass": Field((float, list), nonnegative=True, doc="lumped nodal masses, kg"),
        "labels": Field(list, default=None, doc="node labels (default n0, n1, ...)"),
    },
    "penalty": {
        "stiffness": Field(float, default=None, positive=True,
                           doc="default penalty stiffness, N/m (default 1e3 x the stiffest element)"),
    },
    "element": TableList(ELEMENT),
    "constraint": TableList(CONSTRAINT),
    "rigid": TableList(RIGID),
    "input": TableList(INPUT),
    "output": TableList(OUTPUT),
    "srp": SRP,
    "simulation": SIMULATION,
    "reduction": REDUCTION,
    "impulse": IMPULSE,
}
