"""Structure files (``kind = "structure"``): schema, validation, building.

The format is api.md's "Structure files" plus rigid bodies and a few
options; every key is listed in :data:`SCHEMA` with its unit.  Besides the
schema's per-key checks, :func:`check_spec` verifies the cross-references
(node indices in range, position rows of length ``dim``, keys that belong to
the element type, directions of length ``dim``) and reports the dotted key,
e.g. ``element[1].thickness: must be > 0, got -5e-06``.

Rigid bodies (``[[rigid]]``) become rigid clusters (:mod:`sailctrl.fem.rigid`)
whose generated nodes are appended after the file's nodes, in the order of
the tables, labelled ``<name>_c`` (centre) and ``<name>_r0``...

Keys beyond api.md's minimum (all optional)::

    name = "my_structure"                 # plant name
    [nodes]
    labels = ["hub", "tip", ...]          # node labels (state labels use them)
    mass = 0.1                            # a number: the same mass on every node
    [penalty]
    stiffness = 1.0e6                     # N/m, default of every penalty (1e3 x stiffest element)
    [[element]]                           # truss / cable
    name = "tethers"                      # label used in messages
    rest_length = [1.0, 0.98]             # m, one per element or one for all
    mass_per_length = 0.01                # kg/m, lumped half to each node
    [[constraint]]
    type = "pin"                          # nodes = [[a, b], ...]: a, b held together
    type = "rigid_link"                   # nodes = [[a, b], ...]: distance a-b held
    stiffness = 1.0e7                     # N/m (default [penalty] stiffness)
    [[rigid]]
    name = "hub"
    centre = [0.0, 0.0, 0.0]              # m, centre of mass
    mass = 290.0                          # kg
    inertia = [[750, 0, 2], [0, 400, 0], [2, 0, 410]]   # kg m2 (2-D: one number, polar)
    radius = 1.0                          # m, cluster size (default automatic)
    nodes = [0, 1]                        # structure nodes bound rigidly to the body
    fixed = false                         # hold the centre in place (a pin in 2-D)
    [[input]]
    name = "tz"
    rigid = "hub"                         # a torque on the body, N m ...
    axis = [0.0, 0.0, 1.0]                # ... about this body axis (3-D; 2-D: about z)
    [[output]]
    quantity = "displacement"             # direction . (x - X) (also "position", "velocity")
    [srp]                                 # solar radiation pressure on every membrane triangle
    enabled = true                        # (3-D; a follower load: the flat-plate model of
    sun_direction = [0.0, 0.0, 1.0]       # physics.md section 8, the sail's kernel) - Sun ->
    pressure = 4.56e-6                    # structure, inertial; N/m2; optical coefficients
    reflectivity = 0.91                   # r, specular, B_front, B_back, emissivity_front,
    specular = 0.94                       # emissivity_back as the sail's [srp]
    [simulation]
    dt = 1.0e-3                           # s, default and largest energy-momentum step
    t_final = 0.5                         # s (a record: simulate takes --t-final)
    tol = 1.0e-13                         # Newton tolerance (displacement / structure size)
    [reduction]                           # defaults of `sailctrl reduce`, as for rods5
    [impulse]                             # impulse plot settings, as for rods5

Point masses are nodes with a mass (``nodes.mass``).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConvergenceError, EquilibriumWarning, ModelFileError, ParameterError
from ..modelfile import validate
from .membrane import MembraneGroup
from .rigid import RigidBody, rigid_cluster
from .schema import (CONSTRAINT, ELEMENT, IMPULSE, INPUT, OUTPUT, REDUCTION, RIGID, SCHEMA,
                     SIMULATION, TYPE_KEYS, integration_step)
from .springs import PenaltySprings
from .structure import InputSpec, OutputSpec, Structure
from .truss import TrussGroup

__all__ = ["SCHEMA", "check_spec", "structure_from_spec", "build", "REDUCTION", "IMPULSE",
           "SIMULATION", "ELEMENT", "CONSTRAINT", "RIGID", "INPUT", "OUTPUT"]


def _err(source, key, msg):
    return ModelFileError(f"{source}: {key}: {msg}")


def _vector(value, dim, key, source):
    if not isinstance(value, list) or len(value) != dim or not all(
            isinstance(c, (int, float)) and not isinstance(c, bool) for c in value):
        raise _err(source, key, f"must be a list of {dim} numbers (dim = {dim}), got {value!r}")
    v = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(v)):
        raise _err(source, key, f"must be finite, got {value!r}")
    return v


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _inertia(value, dim, key, source):
    """Check a rigid body's inertia (kg m2): 2-D one number > 0 (polar moment); 3-D 3
    principal moments or a 3 x 3 tensor (rows of 3 numbers), all finite.  Symmetry and
    physical consistency are checked by :func:`~sailctrl.fem.rigid.rigid_cluster`."""
    if dim == 2:
        if not _is_number(value) or not (math.isfinite(value) and value > 0):
            raise _err(source, key, f"must be a finite number > 0 in 2-D (polar moment), "
                       f"got {value!r}")
        return value
    rows = value if isinstance(value, list) and len(value) == 3 else None
    flat = rows is not None and all(_is_number(v) for v in rows)
    tensor = rows is not None and all(isinstance(row, list) and len(row) == 3 and all(
        _is_number(v) for v in row) for row in rows)
    if not (flat or tensor):
        raise _err(source, key, f"must be 3 principal moments or a 3 x 3 tensor (3 rows of 3 "
                   f"numbers) in 3-D, got {value!r}")
    if not np.all(np.isfinite(np.asarray(value, dtype=float))):
        raise _err(source, key, f"must be finite, got {value!r}")
    return value


def _index_list(value, width, nnodes, key, source):
    """Validate a list of node indices (width None) or of index tuples of ``width``."""
    if not isinstance(value, list) or not value:
        raise _err(source, key, f"must be a non-empty list, got {value!r}")
    rows = value if width else [[v] for v in value]
    if width and isinstance(value[0], int) and not isinstance(value[0], bool) and len(value) == width:
        rows = [value]                       # a single element given flat: [0, 1]
    out = []
    for j, row in enumerate(rows):
        if not isinstance(row, list) or (width and len(row) != width):
            raise _err(source, key, f"entry {j} must be a list of {width} node indices, got {row!r}")
        for i in row:
            if not isinstance(i, int) or isinstance(i, bool):
                raise _err(source, key, f"node index must be an integer, got {i!r}")
            if not 0 <= i < nnodes:
                raise _err(source, key, f"node index {i} out of range 0..{nnodes - 1}")
        if width and len(set(row)) != len(row):
            raise _err(source, key, f"entry {j} repeats a node: {row!r}")
        out.append(row)
    return np.asarray(out, dtype=int) if width else np.asarray([r[0] for r in out], dtype=int)


def check_spec(cfg, source="<structure>"):
    """Cross-check a schema-validated structure description; return normalized arrays.

    Raises ModelFileError naming the dotted key of the first problem.
    """
    dim = cfg["dim"]
    pos = cfg["nodes"]["position"]
    if not pos:
        raise _err(source, "nodes.position", "must list at least one node")
    X = np.array([_vector(p, dim, f"nodes.position[{i}]", source) for i, p in enumerate(pos)])
    N = X.shape[0]
    mass = cfg["nodes"]["mass"]
    if isinstance(mass, list):
        if len(mass) != N:
            raise _err(source, "nodes.mass", f"must have one entry per node ({N}), got {len(mass)}")
        for i, m in enumerate(mass):
            if not isinstance(m, (int, float)) or isinstance(m, bool) or not m >= 0:
                raise _err(source, f"nodes.mass[{i}]", f"must be a number >= 0, got {m!r}")
    labels = cfg["nodes"]["labels"]
    if labels is not None and (len(labels) != N or not all(isinstance(s, str) for s in labels)):
        raise _err(source, "nodes.labels", f"must be {N} strings, got {labels!r}")
    if labels is not None and len(set(labels)) != len(labels):
        dup = sorted({v for v in labels if labels.count(v) > 1})
        raise _err(source, "nodes.labels", f"must be distinct (they name the states), "
                   f"repeated: {dup}")
    out = {"X": X, "N": N, "elements": [], "constraints": [], "rigid": []}
    for k, el in enumerate(cfg["element"]):
        key = f"element[{k}]"
        req, opt = TYPE_KEYS[el["type"]]
        for name in ELEMENT:
            if name in ("type", "name", "nodes"):
                continue
            if el[name] is not None and name not in req | opt:
                raise _err(source, f"{key}.{name}", f"is not a key of a {el['type']!r} element "
                           f"(its keys: {sorted(req | opt)})")
        for name in sorted(req):
            if el[name] is None:
                raise _err(source, f"{key}.{name}", f"missing required key for a {el['type']!r} "
                           f"element")
        width = 3 if el["type"] == "membrane" else 2
        conn = _index_list(el["nodes"], width, N, f"{key}.nodes", source)
        rl = el["rest_length"]
        if isinstance(rl, list) and len(rl) != len(conn):
            raise _err(source, f"{key}.rest_length",
                       f"must have one entry per element ({len(conn)}), got {len(rl)}")
        if width == 3:
            d1 = X[conn[:, 1]] - X[conn[:, 0]]
            d2 = X[conn[:, 2]] - X[conn[:, 0]]
            ar = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) if dim == 2 else \
                np.linalg.norm(np.cross(d1, d2), axis=1)
            if np.any(ar <= 1e-14 * (np.max(np.ptp(X, axis=0)) ** 2 + 1e-300)):
                j = int(np.argmin(ar))
                raise _err(source, f"{key}.nodes", f"triangle {conn[j].tolist()} has zero area")
        else:
            lens = np.linalg.norm(X[conn[:, 1]] - X[conn[:, 0]], axis=1)
            if rl is None and np.any(lens == 0):
                j = int(np.argmin(lens))
                raise _err(source, f"{key}.nodes", f"element {conn[j].tolist()} has zero length; "
                           f"give a rest_length")
        out["elements"].append((el, conn))
    for k, c in enumerate(cfg["constraint"]):
        width = None if c["type"] == "fixed" else 2
        out["constraints"].append((c, _index_list(c["nodes"], width, N, f"constraint[{k}].nodes",
                                                  source)))
    names = []
    for k, r in enumerate(cfg["rigid"]):
        key = f"rigid[{k}]"
        c = _vector(r["centre"], dim, f"{key}.centre", source)
        inertia = _inertia(r["inertia"], dim, f"{key}.inertia", source)
        att = _index_list(r["nodes"], None, N, f"{key}.nodes", source) if r["nodes"] else \
            np.zeros(0, dtype=int)
        try:
            cluster = rigid_cluster(c, r["mass"], inertia, dim, r["radius"], r["name"])
        except ParameterError as exc:
            raise _err(source, f"{key}", str(exc)) from None
        if r["name"] in names:
            raise _err(source, f"{key}.name", f"duplicate rigid body name {r['name']!r}")
        names.append(r["name"])
        out["rigid"].append((r, att, cluster))
    ntotal = N + sum(len(cl[0]) for _, _, cl in out["rigid"])
    for k, inp in enumerate(cfg["input"]):
        key = f"input[{k}]"
        if inp["rigid"] is not None:
            if inp["node"] is not None or inp["direction"] is not None:
                raise _err(source, key, "a torque input (rigid = ...) takes axis, not node/direction")
            if inp["rigid"] not in names:
                raise _err(source, f"{key}.rigid", f"unknown rigid body {inp['rigid']!r}; "
                           f"defined: {names}")
            if inp["axis"] is not None:
                if dim == 2:
                    raise _err(source, f"{key}.axis", "2-D torques act about z; omit axis")
                a = _vector(inp["axis"], 3, f"{key}.axis", source)
                if not np.linalg.norm(a) > 0:
                    raise _err(source, f"{key}.axis", f"must be nonzero, got {inp['axis']!r}")
        else:
            if inp["node"] is None or inp["direction"] is None:
                raise _err(source, key, "a force input needs node and direction "
                           "(or rigid = \"<body>\" for a torque)")
            if inp["axis"] is not None:
                raise _err(source, f"{key}.axis", "a force input takes direction, not axis")
            if not inp["node"] < ntotal:
                raise _err(source, f"{key}.node", f"node index {inp['node']} out of range "
                           f"0..{ntotal - 1}")
            d = _vector(inp["direction"], dim, f"{key}.direction", source)
            if not np.linalg.norm(d) > 0:
                raise _err(source, f"{key}.direction", f"must be nonzero (force = u * "
                           f"direction), got {inp['direction']!r}")
    for k, o in enumerate(cfg["output"]):
        if not o["node"] < ntotal:
            raise _err(source, f"output[{k}].node", f"node index {o['node']} out of range "
                       f"0..{ntotal - 1}")
        d = _vector(o["direction"], dim, f"output[{k}].direction", source)
        if not np.linalg.norm(d) > 0:
            raise _err(source, f"output[{k}].direction", f"must be nonzero (y = direction . "
                       f"x), got {o['direction']!r}")
    allnames = [i["name"] for i in cfg["input"]]
    if len(set(allnames)) != len(allnames):
        raise _err(source, "input", f"duplicate input names {allnames}")
    onames = [o["name"] for o in cfg["output"]]
    if len(set(onames)) != len(onames):
        raise _err(source, "output", f"duplicate output names {onames}")
    return out


def structure_from_spec(cfg, source="<structure>"):
    """Build a :class:`Structure` from a validated structure description."""
    chk = check_spec(cfg, source)
    dim, X, N = cfg["dim"], chk["X"], chk["N"]
    mass = cfg["nodes"]["mass"]
    m = np.full(N, float(mass)) if not isinstance(mass, list) else np.asarray(mass, dtype=float)
    labels = list(cfg["nodes"]["labels"] or [f"n{i}" for i in range(N)])
    # default penalty: 1e3 x the stiffest element (N/m)
    stiff = [1.0]
    for el, conn in chk["elements"]:
        if el["type"] == "membrane":
            stiff.append(el["E"] * el["thickness"])
        else:
            L = np.linalg.norm(X[conn[:, 1]] - X[conn[:, 0]], axis=1)
            rl = el["rest_length"]
            if rl is not None:
                L = np.broadcast_to(np.asarray(rl, dtype=float), L.shape)
            stiff.append(float(np.max(el["EA"] / L)))
    kpen = cfg["penalty"]["stiffness"] or 1e3 * max(stiff)
    # rigid clusters: appended nodes
    Xall, mall = [X], [m]
    bodies, links = [], []
    fixed, pins = [], []
    nxt = N
    for r, att, (Xc, mc, axes, rad) in chk["rigid"]:
        idx = list(range(nxt, nxt + len(Xc)))
        nxt += len(Xc)
        Xall.append(Xc)
        mall.append(mc)
        labels += [f"{r['name']}_c"] + [f"{r['name']}_r{i}" for i in range(len(Xc) - 1)]
        k = r["stiffness"] or kpen
        for i in range(len(idx)):
            for j in range(i + 1, len(idx)):
                links.append((idx[i], idx[j], k))
        for a in att:
            for jl, j in enumerate(idx):
                # a node where a cluster node stands (the body's centre) is pinned to it:
                # a link of zero length has no direction (session 27: such a node could not
                # be bound, and a pin could not name the generated node)
                (pins if np.array_equal(X[int(a)], Xc[jl]) else links).append((int(a), j, k))
        bodies.append(RigidBody(r["name"], idx[0], idx[1:], [int(a) for a in att], r["mass"],
                                np.asarray(r["inertia"], dtype=float), axes, rad))
        if r["fixed"]:
            fixed.append((idx[0], k, Xc[0]))
    Xall = np.vstack(Xall)
    mall = np.concatenate(mall)
    groups = []
    tr = {"truss": [], "cable": []}
    mem = []
    for k, (el, conn) in enumerate(chk["elements"]):
        lab = el["name"] or f"element[{k}]"
        labs = [f"{lab}.{j} {conn[j].tolist()}" for j in range(len(conn))]
        if el["type"] == "membrane":
            mem.append((conn, el, labs))
        else:
            rl = el["rest_length"]
            rl = np.full(len(conn), np.nan) if rl is None else np.broadcast_to(
                np.asarray(rl, dtype=float), (len(conn),))
            tr[el["type"]].append((conn, el["EA"], rl, el["damping"] or 0.0,
                                   el["mass_per_length"] or 0.0, labs))
    for name, items in tr.items():
        if items:
            groups.append(TrussGroup(np.vstack([i[0] for i in items]), dim, Xall,
                                     np.concatenate([[i[1]] * len(i[0]) for i in items]),
                                     rest_length=np.concatenate([i[2] for i in items]),
                                     cable=(name == "cable"),
                                     damping=np.concatenate([[i[3]] * len(i[0]) for i in items]),
                                     mass_per_length=np.concatenate([[i[4]] * len(i[0])
                                                                     for i in items]),
                                     labels=sum((i[5] for i in items), []), name=name))
    if mem:
        cat = lambda key, dflt: np.concatenate(  # noqa: E731
            [[dflt if el[key] is None else el[key]] * len(c) for c, el, _ in mem])
        groups.append(MembraneGroup(np.vstack([c for c, _, _ in mem]), dim, Xall,
                                    cat("E", 0.0), cat("nu", 0.0), cat("thickness", 0.0),
                                    density=cat("density", 0.0),
                                    wrinkling=cat("wrinkling", True).astype(float),
                                    damping=cat("damping", 0.0),
                                    labels=sum((labs for _, _, labs in mem), []), name="membrane"))
    for k, (c, nodes) in enumerate(chk["constraints"]):
        kc = c["stiffness"] or kpen
        if c["type"] == "fixed":
            fixed += [(int(i), kc, Xall[i]) for i in nodes]
        elif c["type"] == "pin":
            pins += [(int(a), int(b), kc) for a, b in nodes]
        else:
            links += [(int(a), int(b), kc) for a, b in nodes]
    if links:
        conn = np.array([(a, b) for a, b, _ in links], dtype=int)
        L = np.linalg.norm(Xall[conn[:, 1]] - Xall[conn[:, 0]], axis=1)
        if np.any(L == 0):
            j = int(np.argmin(L))
            raise ModelFileError(f"{source}: rigid link between coincident nodes "
                                 f"{conn[j].tolist()}; use a pin")
        groups.append(TrussGroup(conn, dim, Xall, np.array([k for _, _, k in links]) * L,
                                 labels=[f"link {a}-{b}" for a, b, _ in links], name="link"))
    springs = PenaltySprings(dim, len(Xall), fixed, pins)
    inputs = []
    for inp in cfg["input"]:
        if inp["rigid"] is not None:
            b = [bd.name for bd in bodies].index(inp["rigid"])
            ax = (0.0, 0.0, 1.0) if inp["axis"] is None else tuple(
                np.asarray(inp["axis"], float) / np.linalg.norm(inp["axis"]))
            inputs.append(InputSpec(inp["name"], "torque", body=b, axis=ax))
        else:
            inputs.append(InputSpec(inp["name"], "force", node=inp["node"],
                                    direction=tuple(float(c) for c in inp["direction"])))
    outputs = [OutputSpec(o["name"], o["node"], o["quantity"], tuple(float(c) for c in o["direction"]))
               for o in cfg["output"]]
    srp = _srp_load(cfg.get("srp") or {}, dim, mem, len(Xall), source)
    try:
        return Structure(Xall, mall, groups, springs, bodies, inputs, outputs, labels, srp=srp)
    except ValueError as exc:
        raise ModelFileError(f"{source}: {exc}") from None


def _srp_load(cfg, dim, mem, nnodes, source):
    """The ``[srp]`` table's load on every membrane triangle (None when not enabled)."""
    if not cfg.get("enabled"):
        return None
    if dim != 3:
        raise _err(source, "srp.enabled", f"solar pressure acts on membrane triangles in 3-D, "
                   f"got dim = {dim}")
    if not mem:
        raise _err(source, "srp.enabled", "solar pressure acts on membrane triangles and the "
                   "structure has none (add a [[element]] of type \"membrane\")")
    from ..sail.srp import SRPLoad                  # (it normalizes the sunlight)
    return SRPLoad(np.vstack([c for c, _, _ in mem]), nnodes, cfg)


def build(config, source=""):
    """Build an :class:`~sailctrl.fem.plant.FEPlant` from a validated structure file."""
    from .plant import FEPlant
    s = structure_from_spec(config, source or "<structure>")
    sim = config["simulation"]
    return FEPlant(s, name=config["name"], dt_hint=sim["dt"], meta={"config": config},
                   spec=config, integrator_options={"tol": sim["tol"], "max_step": integration_step(sim)},
                   x_eq=_rest_state(s, source or "<structure>"))


def _rest_state(s, source):
    """The structure's equilibrium at rest: its reference positions, unless prestressed
    elements (``rest_length``) leave forces there; then the static equilibrium
    (:func:`~sailctrl.fem.statics.static_equilibrium`), or the reference with an
    :class:`~sailctrl.errors.EquilibriumWarning` when none is found."""
    import warnings
    from .statics import force_scale, static_equilibrium
    res = float(np.max(np.abs(s.internal_force(s.q_ref)), initial=0.0))
    if res == 0.0:                            # no prestress (the tangent is not needed)
        return None
    scale = force_scale(s)
    try:
        q = static_equilibrium(s, scale=scale)
    except ConvergenceError as exc:
        warnings.warn(f"{source}: the reference configuration is not an equilibrium (max |f| = "
                      f"{res:.3g} N: prestressed elements) and none was found ({exc}); x_eq is "
                      f"the reference configuration", EquilibriumWarning, stacklevel=3)
        return None
    return np.concatenate([q, np.zeros(s.ndof)])


def validate_structure(data, source="<structure>"):
    """Schema-validate a raw structure dictionary (as read from TOML)."""
    return validate(data, SCHEMA, source=source)
