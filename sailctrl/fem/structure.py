"""A finite-element structure: nodes, lumped masses, element families, loads.

:class:`Structure` assembles the constant diagonal (lumped) mass matrix,
the internal force ``f_int(q) + f_damp(q, v)`` and its exact sparse
tangent from vectorized element families, the input forces
``f_ext(q, u)`` (nodal forces along fixed directions, torques on rigid
bodies) and linear outputs (positions, displacements, velocities of nodes
along directions).  The same element kernels give the CasADi expressions
of :class:`~sailctrl.fem.plant.FEPlant`.

Coordinates: ``q`` is the flat node-major vector of the nodal positions
(``[x0, y0, (z0,) x1, ...]``), ``v`` its rate, the state ``x = [q; v]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp

from ..errors import ShapeError
from .rigid import torque_force_expr
from .springs import PenaltySprings

__all__ = ["Structure", "InputSpec", "OutputSpec", "Assembler"]


@dataclass
class InputSpec:
    """A named input: a force at ``node`` along ``direction`` or a torque on ``body``."""

    name: str
    kind: str = "force"          # "force" | "torque"
    node: int = -1
    direction: tuple = ()
    body: int = -1               # index into Structure.rigid_bodies
    axis: tuple = (0.0, 0.0, 1.0)


@dataclass
class OutputSpec:
    """A named output: ``direction . (x_node | x_node - X_node | v_node)``."""

    name: str
    node: int
    quantity: str = "position"   # "position" | "displacement" | "velocity"
    direction: tuple = ()


class Structure:
    """Nodes, masses, element families, penalty springs, rigid bodies, inputs, outputs.

    Parameters
    ----------
    X : (nnodes, dim) array
        Reference (stress-free) nodal positions, m.
    node_mass : (nnodes,) array
        Lumped nodal masses, kg; element masses (densities) are added.
    groups : list of ElementGroup
    springs : PenaltySprings, optional
    rigid_bodies : list of RigidBody, optional
    inputs, outputs : list of InputSpec / OutputSpec
    node_labels : list of str, optional
    srp : sailctrl.sail.srp.SRPLoad, optional
        Solar radiation pressure on membrane triangles (3-D): a follower load, part of
        ``f_ext`` with or without inputs (structure files' ``[srp]``).
    """

    def __init__(self, X, node_mass, groups=(), springs=None, rigid_bodies=(), inputs=(),
                 outputs=(), node_labels=None, srp=None):
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] not in (2, 3):
            raise ShapeError(f"X must have shape (nnodes, 2 or 3), got {X.shape}")
        self.X = X
        self.nnodes, self.dim = X.shape
        self.groups = [g for g in groups if g.nel > 0]
        self.springs = springs or PenaltySprings(self.dim, self.nnodes)
        self.rigid_bodies = list(rigid_bodies)
        self.inputs = list(inputs)
        self.outputs = list(outputs)
        if srp is not None and self.dim != 3:
            raise ShapeError("srp: solar pressure acts on membrane triangles in 3-D, got dim = "
                             f"{self.dim}")
        self.srp = srp
        self.node_labels = list(node_labels) if node_labels is not None else [
            f"n{i}" for i in range(self.nnodes)]
        m = np.asarray(node_mass, dtype=float).reshape(-1).copy()
        if m.shape != (self.nnodes,):
            raise ShapeError(f"node_mass must have {self.nnodes} entries, got {m.shape}")
        for g in self.groups:
            m += g.extra_mass(self.nnodes)
        bad = np.nonzero(~(m > 0))[0]
        if bad.size:
            raise ShapeError(f"node {int(bad[0])} ({self.node_labels[bad[0]]}) has total mass "
                             f"{float(m[bad[0]])!r}; every node needs a positive mass (give it "
                             f"in nodes.mass or through an element density; a node bound to a "
                             f"[[rigid]] body is held to it by penalties and needs its own too)")
        self.node_mass = m
        self.mass = np.repeat(m, self.dim)           # diagonal of M, per dof
        self.q_ref = X.reshape(-1).copy()
        self._build_casadi()

    # -- sizes ---------------------------------------------------------------------------
    @property
    def ndof(self):
        return self.nnodes * self.dim

    @property
    def total_mass(self):
        return float(np.sum(self.node_mass))

    def group(self, name):
        """The element family called ``name`` (``"truss"``, ``"cable"``, ``"membrane"``...)."""
        for g in self.groups:
            if g.name == name:
                return g
        raise KeyError(name)

    # -- numeric mechanics ---------------------------------------------------------------------
    def mass_matrix(self):
        """The constant lumped mass matrix (scipy sparse diagonal, ndof x ndof)."""
        return sp.diags(self.mass, format="csc")

    def split(self, x):
        x = np.asarray(x, dtype=float)
        return x[..., :self.ndof], x[..., self.ndof:]

    def strain_energy(self, q):
        """Elastic + penalty energy at ``q`` (J)."""
        return sum(g.strain_energy(q) for g in self.groups) + self.springs.energy(q)

    def kinetic_energy(self, v):
        v = np.asarray(v, dtype=float)
        return 0.5 * float(np.dot(self.mass * v, v))

    def energy(self, x):
        """Total mechanical energy of state ``x`` (J)."""
        q, v = self.split(x)
        return self.kinetic_energy(v) + self.strain_energy(q)

    def internal_force(self, q, v=None):
        """``f_int(q) (+ f_damp(q, v))``: elastic, penalty and damping forces (N)."""
        q = np.asarray(q, dtype=float)
        f = self.springs.force(q)
        for g in self.groups:
            fe = g.element_forces(q, v)
            f = f + np.bincount(g.dofs.ravel(), fe.ravel(), minlength=self.ndof)
        return f

    def tangent(self, q):
        """Exact sparse tangent stiffness ``d f_int / d q`` (scipy CSC, no damping)."""
        rows, cols, vals = [self.springs.K.tocoo().row], [self.springs.K.tocoo().col], \
            [self.springs.K.tocoo().data]
        for g in self.groups:
            Ke = g.element_tangents(q)
            r = np.repeat(g.dofs[:, :, None], g.ndofe, axis=2)
            rows.append(r.ravel())
            cols.append(np.swapaxes(r, 1, 2).ravel())
            vals.append(Ke.ravel())
        n = self.ndof
        return sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(n, n))

    @property
    def has_external_load(self):
        """True when ``f_ext`` is not zero at zero input (solar pressure)."""
        return self.srp is not None

    def external_force(self, q, u):
        """External forces ``f_ext(q, u)`` (N): the inputs' and the solar pressure's."""
        if self.ninputs == 0 and self.srp is None:
            return np.zeros(self.ndof)
        return np.asarray(self._fext(q, u)).reshape(-1)

    def input_matrix(self, q):
        """``B(q) = d f_ext / d u`` (ndof x m); constant unless there are rigid-body torques."""
        if self.ninputs == 0:
            return np.zeros((self.ndof, 0))
        return np.asarray(self._bq(q))

    def external_jacobian_values(self, q, u):
        """Nonzeros of ``d f_ext / d q`` in the order of :attr:`fext_q_pattern` (or None)."""
        if (self.ninputs == 0 and self.srp is None) or not self.has_follower_loads:
            return None
        return np.asarray(self._fext_q(q, u).nonzeros(), dtype=float)

    @property
    def ninputs(self):
        return len(self.inputs)

    def centre_of_mass(self, q):
        Xq = np.asarray(q, dtype=float).reshape(-1, self.dim)
        return self.node_mass @ Xq / self.total_mass

    def linear_momentum(self, x):
        """Total linear momentum (kg m/s), a dim-vector."""
        _, v = self.split(x)
        return self.node_mass @ np.asarray(v).reshape(-1, self.dim)

    def angular_momentum(self, x):
        """Angular momentum about the mass centre (inertial): scalar (2-D) or 3-vector."""
        q, v = self.split(x)
        Xq = np.asarray(q).reshape(-1, self.dim)
        V = np.asarray(v).reshape(-1, self.dim)
        r = Xq - self.centre_of_mass(q)
        mv = self.node_mass[:, None] * V
        if self.dim == 2:
            return float(np.sum(r[:, 0] * mv[:, 1] - r[:, 1] * mv[:, 0]))
        return np.sum(np.cross(r, mv), axis=0)

    def output_matrix(self):
        """``(C, y0)`` with ``y = C x + y0`` (outputs are linear in the state)."""
        p, n = len(self.outputs), 2 * self.ndof
        C = np.zeros((p, n))
        y0 = np.zeros(p)
        for i, o in enumerate(self.outputs):
            d = np.asarray(o.direction, dtype=float)
            idx = o.node * self.dim + np.arange(self.dim)
            if o.quantity == "velocity":
                C[i, self.ndof + idx] = d
            else:
                C[i, idx] = d
                if o.quantity == "displacement":
                    y0[i] = -float(d @ self.X[o.node])
        return C, y0

    # -- symbolic ---------------------------------------------------------------------------------
    def casadi_internal_force(self, q, v):
        """``f_int(q) + f_damp(q, v)`` as CasADi MX from the mapped element kernels."""
        Q = ca.reshape(q, self.dim, self.nnodes)
        Vn = ca.reshape(v, self.dim, self.nnodes)
        f = self.springs.casadi_force(q)
        for g in self.groups:
            Xe = ca.vertcat(*[Q[:, g.conn[:, a].tolist()] for a in range(g.nnode)])
            Ve = ca.vertcat(*[Vn[:, g.conn[:, a].tolist()] for a in range(g.nnode)])
            fun = g.casadi_function().map(g.nel)
            fe = fun(Xe, Ve, ca.DM(g.parameters()))
            A = sp.csc_matrix((np.ones(g.dofs.size), (g.dofs.ravel(), np.arange(g.dofs.size))),
                              shape=(self.ndof, g.dofs.size))
            f = f + ca.mtimes(ca.DM(A), ca.vec(fe))
        return f

    def casadi_external_force(self, q, u):
        """``f_ext(q, u)`` as a CasADi expression."""
        Q = ca.reshape(q, self.dim, self.nnodes)
        f = ca.MX.zeros(self.ndof) if isinstance(q, ca.MX) else ca.SX.zeros(self.ndof)
        if self.srp is not None:
            f = f + self.srp.casadi_force(q)
        for j, inp in enumerate(self.inputs):
            if inp.kind == "force":
                d = np.zeros(self.ndof)
                d[inp.node * self.dim + np.arange(self.dim)] = inp.direction
                f = f + ca.DM(d) * u[j]
            else:
                body = self.rigid_bodies[inp.body]
                for node, F in torque_force_expr(body, Q, u[j], inp.axis, self.dim):
                    e = np.zeros((self.ndof, self.dim))
                    e[node * self.dim + np.arange(self.dim), np.arange(self.dim)] = 1.0
                    f = f + ca.mtimes(ca.DM(e), F)
        return f

    def _build_casadi(self):
        self.has_follower_loads = (any(i.kind == "torque" for i in self.inputs)
                                   or self.srp is not None)
        self.fext_q_pattern = None
        if self.ninputs == 0 and self.srp is None:
            return
        q = ca.MX.sym("q", self.ndof)
        u = ca.MX.sym("u", self.ninputs)
        f = self.casadi_external_force(q, u)
        self._fext = ca.Function("fext", [q, u], [f])
        self._bq = ca.Function("Bq", [q], [ca.substitute(ca.jacobian(f, u), u,
                                                          ca.DM.zeros(self.ninputs))])
        Jq = ca.jacobian(f, q)
        self._fext_q = ca.Function("fext_q", [q, u], [Jq])
        r, c = Jq.sparsity().get_triplet()
        self.fext_q_pattern = sp.coo_matrix((np.zeros(len(r)), (np.array(r, dtype=int),
                                             np.array(c, dtype=int))), shape=(self.ndof, self.ndof))


class Assembler:
    """Fast repeated assembly of ``diag(d) + sum of element blocks + constant sparse`` in CSC.

    The sparsity pattern is computed once; each call only sums values
    (``np.bincount``), so a Newton iteration does not re-sort indices.
    """

    def __init__(self, structure, extra=()):
        s = structure
        n = s.ndof
        self.n = n
        rows = [np.arange(n)]
        cols = [np.arange(n)]
        self.sizes = [n]
        self.group_idx = []
        for g in s.groups:
            r = np.repeat(g.dofs[:, :, None], g.ndofe, axis=2)
            rows.append(r.ravel())
            cols.append(np.swapaxes(r, 1, 2).ravel())
            self.sizes.append(r.size)
        for M in extra:                       # constant-pattern matrices (scipy COO)
            rows.append(M.row)
            cols.append(M.col)
            self.sizes.append(M.row.size)
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        lin = cols.astype(np.int64) * n + rows
        uniq, self.inv = np.unique(lin, return_inverse=True)
        self.indices = (uniq % n).astype(np.int32)
        ucols = uniq // n
        self.indptr = np.searchsorted(ucols, np.arange(n + 1)).astype(np.int32)
        self.nnz = uniq.size

    def assemble(self, parts):
        """Sum ``parts`` (value arrays in the order given at construction, or callables
        returning them) into CSC."""
        data = np.bincount(self.inv, np.concatenate([np.ravel(p() if callable(p) else p)
                                                     for p in parts]),
                           minlength=self.nnz)
        return sp.csc_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))
