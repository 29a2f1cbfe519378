"""Generated structures: the seed's gossamer lattice and a square membrane grid.

Both generators turn a few parameters into a structure description
(:mod:`sailctrl.fem.files`), which is then validated and built exactly like
a user's structure file.

``kind = "gossamer"`` (the seed's Sec. 4.1.5, Table 2; the seed does not
draw the whole lattice, so this is our faithful reconstruction): a central
rigid disc (radius ``R``, mass ``m``, polar inertia ``m R^2/2``) whose centre
is held by a penalty pin (it rotates freely about z), and one radial arm:
two parallel rails ``lh`` apart made of rods of length ``lv``, a cross tie
``lh`` at the end of every bay, and both diagonals of every bay.  Case 1
makes the diagonals cables (rigid + truss + cable elements), case 2
trusses (rigid + truss only).  Lattice nodes ``2k`` (upper rail) and
``2k+1`` (lower rail) sit at ``x = sqrt(R^2 - (lh/2)^2) + k lv``; nodes 0
and 1 are on the disc's rim and bound to it.  With the default four bays,
node 8 is the outer end of the upper rail.  Input: torque about z on the
disc.  Outputs: displacement and velocity of the output node along x and y.

``kind = "membrane_grid"``: a rectangle meshed by ``nx x ny`` squares split
into two constant-strain triangles (diagonals alternating), one edge held
by penalty springs; nodes ``j (nx + 1) + i`` at ``(i w/nx, j h/ny)``.
"""

from __future__ import annotations

import numpy as np

from ..modelfile import Field, validate
from .files import IMPULSE, REDUCTION, SCHEMA as STRUCTURE_SCHEMA, SIMULATION, build as build_structure

__all__ = ["GOSSAMER_SCHEMA", "MEMBRANE_SCHEMA", "gossamer_spec", "membrane_grid_spec",
           "build_gossamer", "build_membrane_grid"]

GOSSAMER_SCHEMA = {
    "kind": Field(str, choices=("gossamer",), doc="model family"),
    "name": Field(str, default="gossamer", doc="model name"),
    "description": Field(str, default="", doc="free text"),
    "case": Field(int, default=1, choices=(1, 2), doc="1: diagonals are cables; 2: trusses"),
    "hub": {
        "radius": Field(float, default=0.2, positive=True, doc="rigid disc radius, m"),
        "mass": Field(float, default=1.0, positive=True, doc="rigid disc mass, kg"),
        "pinned": Field(bool, default=True, doc="hold the disc's centre (free rotation about z)"),
    },
    "lattice": {
        "bays": Field(int, default=4, minimum=1, doc="number of bays of the arm"),
        "lv": Field(float, default=1.0, positive=True, doc="rail rod length, m"),
        "lh": Field(float, default=0.1, positive=True, doc="cross tie length (rail spacing), m"),
        "node_mass": Field(float, default=0.05, positive=True, doc="lumped mass per lattice node, kg"),
        "EA_rod": Field(float, default=1.0e4, positive=True, doc="axial stiffness of rods, N"),
        "EA_cable": Field(float, default=5.0e3, positive=True, doc="axial stiffness of cables, N"),
        "rod_damping": Field(float, default=0.5, nonnegative=True, doc="rod damping, N s/m"),
        "cable_damping": Field(float, default=0.5, nonnegative=True, doc="cable damping, N s/m"),
    },
    "output_node": Field(int, default=8, minimum=0, doc="node whose motion is the output"),
    "penalty": {"stiffness": Field(float, default=1.0e7, positive=True, doc="N/m")},
    "simulation": SIMULATION,
    "reduction": REDUCTION,
    "impulse": IMPULSE,
}

MEMBRANE_SCHEMA = {
    "kind": Field(str, choices=("membrane_grid",), doc="model family"),
    "name": Field(str, default="membrane_grid", doc="model name"),
    "description": Field(str, default="", doc="free text"),
    "dim": Field(int, default=2, choices=(2, 3), doc="2: in-plane motion; 3: with out-of-plane"),
    "membrane": {
        "width": Field(float, default=1.0, positive=True, doc="x size, m"),
        "height": Field(float, default=1.0, positive=True, doc="y size, m"),
        "nx": Field(int, default=10, minimum=1, doc="squares along x"),
        "ny": Field(int, default=10, minimum=1, doc="squares along y"),
        "E": Field(float, default=3.5e9, positive=True, doc="Young's modulus, Pa"),
        "nu": Field(float, default=0.3, check=lambda v: None if -1 < v < 0.5 else
                    f"must be in (-1, 0.5), got {v!r}", doc="Poisson's ratio"),
        "thickness": Field(float, default=5.0e-6, positive=True, doc="m"),
        "density": Field(float, default=1.4e3, nonnegative=True, doc="kg/m3"),
        "wrinkling": Field(bool, default=True, doc="tension-field model"),
        "node_mass": Field(float, default=0.0, nonnegative=True, doc="extra mass per node, kg"),
        "fixed_edge": Field(str, default="left", choices=("left", "right", "bottom", "top", "none"),
                            doc="edge held by penalty springs"),
    },
    "nodes": {
        "A": Field(int, default=None, minimum=0, doc="input node (default: top-right corner)"),
        "B": Field(int, default=None, minimum=0, doc="output node (default: bottom-right corner)"),
    },
    "excitation": {
        "displacement": Field(list, default=[5e-4, 5e-4], doc="initial displacement of node A, m"),
    },
    "penalty": {"stiffness": Field(float, default=None, positive=True, doc="N/m (default 1e3 E t)")},
    "simulation": SIMULATION,
    "reduction": REDUCTION,
    "impulse": IMPULSE,
}


def gossamer_spec(cfg):
    """Structure description (dict, ``kind = "structure"``) of the gossamer lattice."""
    hub, lat = cfg["hub"], cfg["lattice"]
    R, lv, lh, nb = hub["radius"], lat["lv"], lat["lh"], lat["bays"]
    x0 = float(np.sqrt(max(R * R - 0.25 * lh * lh, 0.0)))
    pos, lab = [], []
    for k in range(nb + 1):
        pos += [[x0 + k * lv, 0.5 * lh], [x0 + k * lv, -0.5 * lh]]
        lab += [f"u{k}", f"l{k}"]
    rails = [[2 * k + s, 2 * k + 2 + s] for k in range(nb) for s in (0, 1)]
    ties = [[2 * k, 2 * k + 1] for k in range(1, nb + 1)]
    diag = [pair for k in range(nb) for pair in ([2 * k, 2 * k + 3], [2 * k + 1, 2 * k + 2])]
    el = [{"type": "truss", "name": "rails", "nodes": rails, "EA": lat["EA_rod"],
           "damping": lat["rod_damping"]},
          {"type": "truss", "name": "ties", "nodes": ties, "EA": lat["EA_rod"],
           "damping": lat["rod_damping"]}]
    if cfg["case"] == 1:
        el.append({"type": "cable", "name": "diagonals", "nodes": diag, "EA": lat["EA_cable"],
                   "damping": lat["cable_damping"]})
    else:
        el.append({"type": "truss", "name": "diagonals", "nodes": diag, "EA": lat["EA_rod"],
                   "damping": lat["rod_damping"]})
    o = cfg["output_node"]
    return {
        "kind": "structure", "name": cfg["name"], "description": cfg["description"], "dim": 2,
        "nodes": {"position": pos, "mass": [lat["node_mass"]] * len(pos), "labels": lab},
        "penalty": {"stiffness": cfg["penalty"]["stiffness"]},
        "element": el,
        "rigid": [{"name": "hub", "centre": [0.0, 0.0], "mass": hub["mass"],
                   "inertia": 0.5 * hub["mass"] * R * R, "radius": R, "nodes": [0, 1],
                   "fixed": hub["pinned"]}],
        "input": [{"name": "tau_z", "rigid": "hub"}],
        "output": [
            {"name": f"node{o}_dx", "node": o, "quantity": "displacement", "direction": [1.0, 0.0]},
            {"name": f"node{o}_dy", "node": o, "quantity": "displacement", "direction": [0.0, 1.0]},
            {"name": f"node{o}_vx", "node": o, "quantity": "velocity", "direction": [1.0, 0.0]},
            {"name": f"node{o}_vy", "node": o, "quantity": "velocity", "direction": [0.0, 1.0]},
        ],
        "simulation": cfg["simulation"], "reduction": cfg["reduction"], "impulse": cfg["impulse"],
    }


def membrane_grid_spec(cfg):
    """Structure description of the membrane grid; also returns ``(A, B)`` node indices."""
    mb = cfg["membrane"]
    nx, ny, w, h, dim = mb["nx"], mb["ny"], mb["width"], mb["height"], cfg["dim"]
    idx = lambda i, j: j * (nx + 1) + i  # noqa: E731
    pos = []
    for j in range(ny + 1):
        for i in range(nx + 1):
            p = [i * w / nx, j * h / ny]
            pos.append(p + [0.0] if dim == 3 else p)
    tri = []
    for j in range(ny):
        for i in range(nx):
            a, b, c, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
            tri += [[a, b, c], [a, c, d]] if (i + j) % 2 == 0 else [[a, b, d], [b, c, d]]
    edges = {"left": [idx(0, j) for j in range(ny + 1)],
             "right": [idx(nx, j) for j in range(ny + 1)],
             "bottom": [idx(i, 0) for i in range(nx + 1)],
             "top": [idx(i, ny) for i in range(nx + 1)], "none": []}
    A = cfg["nodes"]["A"] if cfg["nodes"]["A"] is not None else idx(nx, ny)
    B = cfg["nodes"]["B"] if cfg["nodes"]["B"] is not None else idx(nx, 0)
    e = [1.0, 0.0, 0.0][:dim]
    f = [0.0, 1.0, 0.0][:dim]
    kpen = cfg["penalty"]["stiffness"] or 1e3 * mb["E"] * mb["thickness"]
    spec = {
        "kind": "structure", "name": cfg["name"], "description": cfg["description"], "dim": dim,
        "nodes": {"position": pos, "mass": [mb["node_mass"]] * len(pos)},
        "penalty": {"stiffness": kpen},
        "element": [{"type": "membrane", "name": "membrane", "nodes": tri, "E": mb["E"],
                     "nu": mb["nu"], "thickness": mb["thickness"], "density": mb["density"],
                     "wrinkling": mb["wrinkling"]}],
        "constraint": ([{"type": "fixed", "nodes": edges[mb["fixed_edge"]]}]
                       if mb["fixed_edge"] != "none" else []),
        "input": [{"name": "fxA", "node": A, "direction": e},
                  {"name": "fyA", "node": A, "direction": f}],
        "output": [{"name": "xB", "node": B, "quantity": "displacement", "direction": e},
                   {"name": "yB", "node": B, "quantity": "displacement", "direction": f}],
        "simulation": cfg["simulation"], "reduction": cfg["reduction"], "impulse": cfg["impulse"],
    }
    return spec, A, B


def _finish(spec, source, cfg, extra_meta):
    spec = validate(spec, STRUCTURE_SCHEMA, source=source)
    plant = build_structure(spec, source)
    plant.meta["config"] = cfg
    plant.meta["structure"] = spec
    plant.meta.update(extra_meta)
    return plant


def build_gossamer(cfg, source=""):
    """Build the gossamer lattice plant (case 1 or 2) from a validated file."""
    return _finish(gossamer_spec(cfg), source or "<gossamer>", cfg,
                   {"output_node": cfg["output_node"]})


def build_membrane_grid(cfg, source=""):
    """Build the membrane grid plant from a validated file.

    ``plant.meta["node_A"]``, ``["node_B"]`` are the input/output nodes and
    ``plant.meta["x0_excited"]`` the seed's initial state (node A displaced
    by ``excitation.displacement``, at rest).
    """
    spec, A, B = membrane_grid_spec(cfg)
    plant = _finish(spec, source or "<membrane_grid>", cfg, {"node_A": A, "node_B": B})
    d = np.zeros(plant.structure.dim)
    disp = np.asarray(cfg["excitation"]["displacement"], dtype=float).reshape(-1)
    d[:min(len(disp), len(d))] = disp[:len(d)]
    P = plant.positions(plant.x_eq).copy()
    P[A] += d
    plant.meta["x0_excited"] = plant.state_from(P)
    return plant
