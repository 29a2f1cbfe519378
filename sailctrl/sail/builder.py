"""The spinning square solar sail (IKAROS class): geometry, mesh, structure, plant.

Geometry (physics.md section 2; the seed's Figs. 1-2), in the hub's body
frame at the reference (stress-free, deployed) configuration, sail in the
plane ``z = 0``, spin axis ``+z``:

* a square of side ``sail.side`` with a square central opening of side
  ``sail.opening``, both with edges along x and y;
* four trapezoid **petals**.  Petal ``k`` (k = 0..3) is the base petal (the
  one whose outer edge is the line ``x = side/2``) turned by ``90 deg * k``
  about z.  In the base petal, row ``j = 0..n`` lies at
  ``x_j = a + (b - a) j / n`` (``a = opening/2``, ``b = side/2``) and spans
  ``|y| <= x_j - d`` with ``2n`` element columns, where ``d = bridge.width /
  sqrt(2)``: the petal's lateral edges run parallel to the diagonals, set
  back so that a strip of perpendicular width ``bridge.width`` is left along
  each diagonal.  Quads are split into two constant-strain triangles with
  alternating diagonals;
* four **bridges**, one element wide, fill those strips: bridge ``k`` joins
  the high edge (``i = 2n``) of petal ``k`` to the low edge (``i = 0``) of
  petal ``k + 1`` row by row, and ends in a triangle at the square's corner
  ``k`` (angle ``45 + 90 k`` deg), a node of its own;
* a **tip tether** (cable) from each corner outward along the diagonal to
  a **tip mass** ``tip.mass`` (tips 1..4 counter-clockwise from ``(+x, +y)``);
* **center tethers** (cables, with strain-rate damping): ``tethers.center_per_petal``
  per petal, from inner-edge nodes of the petal inward to anchor nodes on
  the hub's rim (radius ``hub.radius``): radially in the sail plane by
  default.  ``tethers.center_anchor_angle`` turns the anchors about the spin
  axis by that angle, alternately + and - along a petal's tethers (a V,
  mirror-symmetric on each petal for an even ``center_per_petal``; with an
  odd count the last one is turned +); ``tethers.center_anchor_z`` puts
  them alternately that far above and below the sail plane (two rows).
  In-plane tethers meet a hub-sail *tilt* at right angles, and radial ones
  also a *twist*: they stretch only to second order there, and their
  damping hardly acts on those modes.  The V couples the twist (the
  in-plane oscillation) to first order, the two rows the tilt (nutation);
* the **hub**: a rigid cluster (:func:`sailctrl.fem.rigid_cluster`) of
  ``hub.mass`` and inertia tensor ``hub.inertia`` about its centre (at the
  origin), the anchor nodes bound to it by stiff penalty links.  The anchor
  nodes' own masses (``hub.anchor_mass``) are part of the hub: the cluster
  gets ``hub.mass - sum(anchor masses)`` and the inertia tensor minus the
  anchors', so the hub as a whole has exactly ``hub.mass`` and ``hub.inertia``.

Membrane mass: the petals carry ``membrane.areal_density`` (kg/m2, an
effective value including thin-film solar cells and reflectivity control
devices; the bare 7.5 um polyimide film is ``1.42e3 * 7.5e-6 = 0.0107``
kg/m2), the bridges ``bridge.areal_density``; element density is the areal
density divided by the thickness, lumped a third per node.

Tether stiffness: ``tethers.center_EA`` and ``tip_EA`` are *effective* axial
stiffnesses (default 100 N).  A 0.75 m Kevlar-class tether (EA ~ 1e4 N)
carrying the ~0.3 N of centrifugal tension at 1 rpm stretches 20 um, so a
hub wobble of a few micro-radians slackens it: the energy-momentum step's
Newton iteration then chatters between taut and slack on nearly every step
(we measured 40 iterations and step cuts per step).  At 100 N the same
tension stretches the tether 2 mm, which also stands for the compliance of
the attachments; raise it to study stiff tethers.

Node order: petal 0 rows (``p0_j_i``, ``j`` outer loop), petals 1..3, the 4
corners, the 4 tips, the anchors, then the hub cluster (``hub_c``,
``hub_r0..5``) appended by the structure builder.
"""

from __future__ import annotations

import numpy as np

from ..errors import ModelFileError
from ..fem.files import IMPULSE, REDUCTION, structure_from_spec
from ..fem.schema import SRP, _fraction, _real
from ..fem.files import SCHEMA as STRUCTURE_SCHEMA
from ..modelfile import Field, validate
from .equilibrium import _rotate

__all__ = ["SCHEMA", "sail_spec", "build_sail", "SailGeometry"]


def _nu(v):
    return None if -1.0 < v < 0.5 else f"must be in (-1, 0.5), got {v!r}"


def _anchor_angle(v):
    if not -60.0 <= v <= 60.0:
        return f"must be within [-60, 60] deg, got {v!r}"
    return None


def _inertia(v):
    if not (isinstance(v, list) and len(v) == 3 and all(isinstance(r, list) and len(r) == 3
                                                        for r in v)):
        return f"must be a 3 x 3 tensor (list of 3 rows), got {v!r}"
    if not all(_real(c) for r in v for c in r):
        return f"must hold 9 finite numbers, got {v!r}"
    J = np.asarray(v, dtype=float)
    if not np.allclose(J, J.T, rtol=0, atol=1e-12 * np.abs(J).max()):
        return f"must be symmetric, got {v!r}"
    ev = np.linalg.eigvalsh(J)
    if np.any(ev <= 0) or np.any(np.sum(ev) / 2 - ev <= 0):
        return f"principal moments {ev.tolist()} are not those of a physical 3-D body"
    return None


def pretensioned_length(length, EA, tension):
    """Rest length of a cable of length ``length`` that carries ``tension`` (N) at that length.

    The cable kernel's force at length ``l`` is ``EA e l / L0`` with the Green strain
    ``e = (l^2 - L0^2) / (2 L0^2)`` (:class:`~sailctrl.fem.TrussGroup`), so ``x = L0 / l``
    solves ``(2 tension / EA) x^3 + x^2 - 1 = 0`` (one root in (0, 1]; Newton from 1, monotone).
    """
    a = 2.0 * float(tension) / float(EA)
    x = 1.0
    for _ in range(60):
        step = (a * x ** 3 + x * x - 1.0) / (3.0 * a * x * x + 2.0 * x)
        x -= step
        if abs(step) < 1e-16:
            break
    return np.asarray(length, dtype=float) * x


SIMULATION = {
    "dt": Field(float, default=1.0, positive=True,
                doc="default sample step (and largest energy-momentum step unless max_step), s"),
    "t_final": Field(float, default=2000.0, positive=True, doc="default horizon, s"),
    "tol": Field(float, default=1e-7, positive=True,
                 doc="Newton tolerance of the energy-momentum step (relative displacement)"),
    "max_step": Field(float, default=None, positive=True,
                      doc="largest energy-momentum step, s, when finer than dt (default dt)"),
}

SCHEMA = {
    "kind": Field(str, choices=("solar_sail",), doc="model family"),
    "name": Field(str, default="solar_sail", doc="model name"),
    "description": Field(str, default="", doc="free text"),
    "sail": {
        "side": Field(float, default=14.0, positive=True, doc="side of the square sail, m"),
        "opening": Field(float, default=3.0, positive=True,
                         doc="side of the square central opening, m"),
    },
    "membrane": {
        "E": Field(float, default=3.0e9, positive=True, doc="Young's modulus of the film, Pa"),
        "nu": Field(float, default=0.3, check=_nu, doc="Poisson's ratio"),
        "thickness": Field(float, default=7.5e-6, positive=True, doc="film thickness, m"),
        "density": Field(float, default=1.42e3, positive=True,
                         doc="film density, kg/m3 (bare-film mass, reported only)"),
        "areal_density": Field(float, default=0.08, positive=True,
                               doc="effective areal density of the petals incl. devices, kg/m2"),
        "wrinkling": Field(bool, default=True, doc="tension-field (wrinkle/slack) model"),
        "damping": Field(float, default=0.0, nonnegative=True,
                         doc="Kelvin-Voigt retardation time of the film (petals and bridges), s: "
                             "damping stress = damping x taut plane-stress moduli x strain rate"),
    },
    "bridge": {
        "width": Field(float, default=0.3, positive=True,
                       doc="width of the bridge strips along the diagonals, m"),
        "thickness": Field(float, default=7.5e-6, positive=True, doc="m"),
        "areal_density": Field(float, default=0.01065, positive=True,
                               doc="kg/m2 (bare film: 1.42e3 kg/m3 x 7.5 um)"),
    },
    "mesh": {
        "n": Field(int, minimum=1, default=7,
                   doc="elements across a petal (inner to outer edge); 2n along its edges"),
    },
    "hub": {
        "mass": Field(float, default=290.0, positive=True, doc="hub (spacecraft bus) mass, kg"),
        "inertia": Field(list, default=[[66.0, 0.0, 0.5], [0.0, 69.0, 0.0], [0.5, 0.0, 91.0]],
                         check=_inertia,
                         doc="inertia tensor about the hub centre, body axes, kg m2"),
        "radius": Field(float, default=0.79, positive=True,
                        doc="radius of the tether anchors on the hub, m"),
        "height": Field(float, default=0.95, positive=True, doc="hub height, m (plots only)"),
        "anchor_mass": Field(float, default=0.5, positive=True,
                             doc="mass of each tether-anchor node (part of hub.mass), kg"),
        "cluster_radius": Field(float, default=None, positive=True,
                                doc="radius of the rigid cluster's axis nodes, m (default auto)"),
    },
    "tethers": {
        "center_per_petal": Field(int, default=2, minimum=1, doc="center tethers per petal"),
        "center_EA": Field(float, default=100.0, positive=True,
                           doc="axial stiffness of a center tether, N"),
        "center_damping": Field(float, default=5.0, nonnegative=True,
                                doc="center tether damping, N s/m (while taut)"),
        "center_anchor_angle": Field(float, default=0.0, check=_anchor_angle,
                                     doc="anchor offset about the spin axis, deg, alternating "
                                         "+/- along a petal's tethers (0 = radial)"),
        "center_anchor_z": Field(float, default=0.0, nonnegative=True,
                                 doc="anchor height off the sail plane, m, alternating +/- "
                                     "along a petal's tethers (0 = in the plane)"),
        "center_pretension": Field(float, default=0.0, nonnegative=True,
                                   doc="tension of a center tether in the reference geometry, "
                                       "N: its rest length is shortened to carry it there "
                                       "(0 = unstretched; the equilibrium redistributes it)"),
        "tip_length": Field(float, default=1.0, positive=True, doc="tip tether length, m"),
        "tip_EA": Field(float, default=100.0, positive=True,
                        doc="axial stiffness of a tip tether, N"),
        "tip_damping": Field(float, default=0.0, nonnegative=True,
                             doc="tip tether damping, N s/m"),
    },
    "tip": {
        "mass": Field(float, default=0.5, positive=True, doc="mass of each tip mass, kg"),
    },
    "spin": {
        "rate_rpm": Field(float, default=2.0, positive=True,
                          doc="spin rate of the relative equilibrium, rpm"),
    },
    "srp": {
        **SRP,
        "rcd_width": Field(float, default=0.0, nonnegative=True,
                           doc="width (m) of the reflectivity-control strip along each petal's "
                               "outer edge; > 0 adds inputs refl1..refl4 (one per petal, "
                               "0 = reflective, 1 = diffuse)"),
        "reflectivity_off": Field(float, default=0.3, nonnegative=True, check=_fraction,
                                  doc="reflectivity of a device switched to its diffuse state"),
    },
    "equilibrium": {
        "tol": Field(float, default=1e-5, positive=True,
                     doc="largest residual acceleration of the rotating-frame equilibrium, "
                         "relative to the largest centrifugal acceleration"),
        "max_iter": Field(int, default=300, minimum=1, doc="relaxation iterations"),
        "prestretch": Field(float, default=1e-6, positive=True,
                            doc="initial radial stretch of the reference (makes it taut)"),
    },
    "penalty": {
        "stiffness": Field(float, default=None, positive=True,
                           doc="hub cluster link stiffness, N/m (default 1e3 x E t)"),
    },
    "simulation": SIMULATION,
    "reduction": REDUCTION,
    "impulse": IMPULSE,
}


class SailGeometry:
    """Node positions, triangles, tethers and labels of the sail (no hub cluster)."""

    def __init__(self, cfg, source="<solar_sail>"):
        sl, br, me, hub, te = (cfg["sail"], cfg["bridge"], cfg["mesh"], cfg["hub"],
                               cfg["tethers"])
        n = me["n"]
        m = 2 * n
        a, b = 0.5 * sl["opening"], 0.5 * sl["side"]
        d = br["width"] / np.sqrt(2.0)
        err = lambda k, msg: ModelFileError(f"{source}: {k}: {msg}")  # noqa: E731
        if not a < b:
            raise err("sail.opening", f"must be smaller than sail.side ({sl['side']}), got "
                      f"{sl['opening']}")
        if not d < 0.5 * a:
            raise err("bridge.width", f"must be < opening/(2 sqrt 2) x 2 = {np.sqrt(2) * a:.4g} m "
                      f"so the petals' inner edges keep a length, got {br['width']}")
        if not hub["radius"] < a:
            raise err("hub.radius", f"must be smaller than half the opening ({a}), got "
                      f"{hub['radius']}")
        npet = (n + 1) * (m + 1)
        self.n, self.m, self.a, self.b, self.d = n, m, a, b, d
        base = np.zeros((n + 1, m + 1, 3))
        for j in range(n + 1):
            x = a + (b - a) * j / n
            base[j, :, 0] = x
            base[j, :, 1] = np.linspace(-(x - d), x - d, m + 1)
        pos, labels = [], []
        self.petal_index = np.zeros((4, n + 1, m + 1), dtype=int)
        for k in range(4):
            c, s = np.cos(0.5 * np.pi * k), np.sin(0.5 * np.pi * k)
            Rk = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
            P = base.reshape(-1, 3) @ Rk.T
            P[np.abs(P) < 1e-14] = 0.0
            self.petal_index[k] = k * npet + np.arange(npet).reshape(n + 1, m + 1)
            pos.append(P)
            labels += [f"p{k}_{j}_{i}" for j in range(n + 1) for i in range(m + 1)]
        nxt = 4 * npet
        ang = np.pi / 4 + 0.5 * np.pi * np.arange(4)
        diag = np.stack([np.cos(ang), np.sin(ang), np.zeros(4)], axis=1)
        self.corner = nxt + np.arange(4)
        pos.append(b * np.sqrt(2.0) * diag)
        labels += [f"corner{k + 1}" for k in range(4)]
        nxt += 4
        self.tip = nxt + np.arange(4)
        pos.append((b * np.sqrt(2.0) + te["tip_length"]) * diag)
        labels += [f"tip{k + 1}" for k in range(4)]
        nxt += 4
        # petal triangles (counter-clockwise seen from +z)
        pet = []
        for k in range(4):
            I = self.petal_index[k]
            for j in range(n):
                for i in range(m):
                    A, B, C, D = I[j, i], I[j + 1, i], I[j + 1, i + 1], I[j, i + 1]
                    pet += [[A, B, C], [A, C, D]] if (i + j) % 2 == 0 else [[A, B, D], [B, C, D]]
        bri = []
        for k in range(4):
            H = self.petal_index[k][:, m]
            L = self.petal_index[(k + 1) % 4][:, 0]
            for j in range(n):
                bri += [[H[j], H[j + 1], L[j + 1]], [H[j], L[j + 1], L[j]]]
            bri.append([H[n], self.corner[k], L[n]])
        self.petal_tri = np.array(pet, dtype=int)
        self.bridge_tri = np.array(bri, dtype=int)
        self.tip_tethers = np.stack([self.corner, self.tip], axis=1)
        # center tethers: inner-edge nodes (row 0) to anchors on the hub rim
        N = te["center_per_petal"]
        cols = [int(round((k + 1) * m / (N + 1))) for k in range(N)]
        cols = sorted(set(cols))
        if len(cols) != N:
            raise err("tethers.center_per_petal", f"{N} tethers do not fit on the {m + 1} inner-edge "
                      f"nodes of a petal (mesh.n = {n}); use fewer or a finer mesh")
        anchors, ct = [], []
        P = np.vstack(pos)
        off = np.radians(te["center_anchor_angle"])
        for k in range(4):
            for j, i in enumerate(cols):
                node = self.petal_index[k][0, i]
                sign = 1.0 if j % 2 == 0 else -1.0
                p = _rotate(P[node][None, :], np.array([0.0, 0.0, sign * off]))[0]
                p = hub["radius"] * p / np.linalg.norm(p)
                p[2] = sign * te["center_anchor_z"]
                anchors.append(p)
                ct.append([node, nxt])
                labels.append(f"anchor{len(anchors)}")
                nxt += 1
        self.anchor = np.array([c[1] for c in ct], dtype=int)
        self.center_tethers = np.array(ct, dtype=int)
        pos.append(np.array(anchors))
        self.X = np.vstack(pos)
        self.labels = labels
        self.nnodes = self.X.shape[0]
        self.outer_edge = [self.petal_index[k][n, :] for k in range(4)]


def sail_spec(cfg, source="<solar_sail>"):
    """The structure description (``kind = "structure"``) of the sail, and its geometry."""
    geo = SailGeometry(cfg, source)
    mb, br, hub, te, tip = cfg["membrane"], cfg["bridge"], cfg["hub"], cfg["tethers"], cfg["tip"]
    mass = np.zeros(geo.nnodes)
    mass[geo.tip] = tip["mass"]
    mass[geo.anchor] = hub["anchor_mass"]
    # the hub cluster carries the hub's mass and inertia minus the anchors'
    J = np.asarray(hub["inertia"], dtype=float)
    XA = geo.X[geo.anchor]
    mA = hub["anchor_mass"]
    JA = sum(mA * (r @ r * np.eye(3) - np.outer(r, r)) for r in XA)
    mc = hub["mass"] - mA * len(XA)
    if not mc > 0:
        raise ModelFileError(f"{source}: hub.anchor_mass: the {len(XA)} anchors "
                             f"({mA * len(XA):g} kg) must weigh less than hub.mass ({hub['mass']:g})")
    Jc = J - JA
    ev = np.linalg.eigvalsh(Jc)
    if np.any(ev <= 0) or np.any(np.sum(ev) / 2 - ev <= 1e-9 * np.sum(ev)):
        raise ModelFileError(f"{source}: hub.anchor_mass: the anchors' inertia leaves the hub "
                             f"cluster a non-physical inertia {ev.tolist()}; lower hub.anchor_mass")
    kpen = cfg["penalty"]["stiffness"] or 1e3 * mb["E"] * mb["thickness"]
    center = {"type": "cable", "name": "center_tether", "nodes": geo.center_tethers.tolist(),
              "EA": te["center_EA"], "damping": te["center_damping"]}
    if te["center_pretension"] > 0:         # 0: no rest_length, the reference is unstretched
        d = geo.X[geo.center_tethers[:, 1]] - geo.X[geo.center_tethers[:, 0]]
        center["rest_length"] = pretensioned_length(np.linalg.norm(d, axis=1), te["center_EA"],
                                                    te["center_pretension"]).tolist()
    elements = [
        {"type": "membrane", "name": "petal", "nodes": geo.petal_tri.tolist(), "E": mb["E"],
         "nu": mb["nu"], "thickness": mb["thickness"],
         "density": mb["areal_density"] / mb["thickness"], "wrinkling": mb["wrinkling"],
         "damping": mb["damping"]},
        {"type": "membrane", "name": "bridge", "nodes": geo.bridge_tri.tolist(), "E": mb["E"],
         "nu": mb["nu"], "thickness": br["thickness"],
         "density": br["areal_density"] / br["thickness"], "wrinkling": mb["wrinkling"],
         "damping": mb["damping"]},
        center,
        {"type": "cable", "name": "tip_tether", "nodes": geo.tip_tethers.tolist(),
         "EA": te["tip_EA"], "damping": te["tip_damping"]},
    ]
    spec = {
        "kind": "structure", "name": cfg["name"], "description": cfg["description"], "dim": 3,
        "nodes": {"position": geo.X.tolist(), "mass": mass.tolist(), "labels": geo.labels},
        "penalty": {"stiffness": kpen},
        "element": elements,
        "rigid": [{"name": "hub", "centre": [0.0, 0.0, 0.0], "mass": mc, "inertia": Jc.tolist(),
                   "nodes": geo.anchor.tolist(), "stiffness": kpen}],
        "input": [{"name": f"t{a}", "rigid": "hub", "axis": ax}
                  for a, ax in zip("xyz", ([1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]))],
        "simulation": {k: cfg["simulation"][k] for k in ("dt", "t_final", "tol", "max_step")
                       if cfg["simulation"][k] is not None},
        "reduction": cfg["reduction"], "impulse": cfg["impulse"],
    }
    if hub["cluster_radius"] is not None:
        spec["rigid"][0]["radius"] = hub["cluster_radius"]
    return spec, geo


def build_structure(cfg, source="<solar_sail>"):
    """``(Structure, geometry, spec)`` of a validated sail configuration."""
    spec, geo = sail_spec(cfg, source)
    spec = validate(spec, STRUCTURE_SCHEMA, source=source)
    s = structure_from_spec(spec, source)
    return s, geo, spec


def build_sail(cfg, source=""):
    """Build the sail plant (:class:`~sailctrl.sail.plant.SailPlant`) from a validated file.

    The spinning relative equilibrium at ``spin.rate_rpm`` is found by
    :func:`~sailctrl.sail.equilibrium.spinning_equilibrium` and becomes
    ``plant.x_eq``.
    """
    from .plant import SailPlant
    return SailPlant.from_config(cfg, source or "<solar_sail>")
