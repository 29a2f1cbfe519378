"""Natural frequencies and mode shapes about a spinning relative equilibrium.

In the frame turning with the spin (rate ``Omega`` about the inertial z axis
through the mass centre, :mod:`sailctrl.sail.equilibrium`) a small motion
``dq`` about the relative equilibrium ``q_eq`` obeys

    M dq'' + (G + C) dq' + (K_T(q_eq) - Omega^2 M P) dq = 0,

with ``M`` the lumped mass matrix, ``K_T`` the exact tangent of the internal
forces (elements and penalty links, :meth:`sailctrl.fem.Structure.tangent`),
``P = diag(1, 1, 0)`` per node (centrifugal softening), the gyroscopic
(Coriolis) matrix ``G = 2 Omega M [e_z]x`` (``[e_z]x v = e_z x v``) and,
optionally, the linearized strain-rate damping ``C`` of the tethers.  With
``p = M^(1/2) dq`` this is the quadratic eigenproblem
``(s^2 I + s G~ + K~) p = 0``, solved in the first-order form
``z' = A z``, ``A = [[0, I], [-K~, -G~]]``: densely (``scipy.linalg.eig``)
for small structures, otherwise by shift-invert Arnoldi
(``scipy.sparse.linalg.eigs``) around a small real shift, where one sparse LU
of ``K~ + sigma G~ + sigma^2 I`` (size ``ndof``) applies ``(A - sigma I)^-1``.
Undamped, a stable gyroscopic system has purely imaginary eigenvalues
``s = +- i omega``; the frequencies are ``omega``.

Rigid-body modes of the free craft, seen in the rotating frame:

* **zero frequency** (each a Jordan pair ``s = 0``): the spin angle and the
  translation along the spin axis;
* **exactly Omega**: the two in-plane translations (a uniform drift looks, in
  the rotating frame, like a circle at ``Omega``) and the tilt of the spin
  axis (the craft spinning rigidly about a slightly tilted axis, whose tilt
  turns backwards at ``Omega`` in the rotating frame);
* for a rigid body also the **nutation**, at ``(I_s/I_t - 1) Omega``
  (axisymmetric) in the body frame.

So "rigid" is decided here by the mode *shape*, not the frequency: a mode is
rigid when its M-weighted projection on the six rigid motions of ``q_eq``
(three translations, three infinitesimal rotations) holds at least
``1 - rigid_tol`` of it.  Zero-frequency modes are counted separately
(``n_zero``).  For a flexible craft the nutation involves deformation and is
listed among the flexible modes with its ``rigid_content``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ConvergenceError, ParameterError, ShapeError

__all__ = ["SpinningModes", "spinning_modes", "rigid_basis", "damping_matrix"]


@dataclass
class SpinningModes:
    """Natural frequencies and mode shapes about a spinning relative equilibrium.

    Attributes
    ----------
    omega : float
        Spin rate of the equilibrium, rad/s.
    frequencies : (n,) array
        The first flexible natural frequencies, rad/s, ascending.
    frequencies_hz : (n,) array
        The same in Hz.
    shapes : (ndof, n) complex array
        Mode shapes in the rotating frame (physical coordinates ``dq``),
        normalized to ``phi^H M phi = 1``; gyroscopic modes are complex (the
        real and imaginary parts are a quarter period apart).
    rigid_content : (n,) array
        M-weighted fraction of each flexible mode lying in the rigid-body motions.
    decay_rates : (n,) array
        ``-Re s`` (1/s): zero up to round-off when undamped, the modal decay
        rate with ``damping=True``.
    damping_ratios : (n,) array
        ``-Re s / |s|``.
    rigid_frequencies : (k,) array
        Frequencies (rad/s) of the rigid-body modes found (zero ones included).
    n_rigid : int
        Number of rigid-body modes found (``len(rigid_frequencies)``).
    n_zero : int
        Number of zero-frequency modes (``|s| <= zero_tol * scale``): the spin
        angle and the axial translation of a free spinning craft (six at
        zero spin).
    n_mechanisms : int
        Zero-frequency modes that are not rigid motions (zero stiffness: e.g.
        nodes held only by slack elements); they are listed among the flexible
        modes, at frequency ~0.
    ndof : int
    method : str
        ``"dense"`` or ``"shift-invert"``.
    max_real_part : float
        Largest ``|Re s|`` over the undamped modes returned, 1/s (a check:
        zero for a stable conservative gyroscopic system).
    """

    omega: float
    frequencies: np.ndarray
    frequencies_hz: np.ndarray
    shapes: np.ndarray
    rigid_content: np.ndarray
    decay_rates: np.ndarray
    damping_ratios: np.ndarray
    rigid_frequencies: np.ndarray
    n_rigid: int
    n_zero: int
    n_mechanisms: int
    ndof: int
    method: str
    max_real_part: float = 0.0
    info: dict = field(default_factory=dict)

    @property
    def periods(self):
        """Periods of the flexible modes, s."""
        return 2.0 * np.pi / self.frequencies

    def summary(self):
        """A JSON-ready dict of the numbers (no mode shapes)."""
        return {
            "omega_rad_s": float(self.omega),
            "ndof": int(self.ndof),
            "method": self.method,
            "frequencies_rad_s": [float(w) for w in self.frequencies],
            "frequencies_hz": [float(f) for f in self.frequencies_hz],
            "frequency_over_spin": ([float(w / self.omega) for w in self.frequencies]
                                    if self.omega > 0 else None),
            "rigid_content": [float(c) for c in self.rigid_content],
            "damping_ratios": [float(z) for z in self.damping_ratios],
            "n_rigid": int(self.n_rigid),
            "n_zero": int(self.n_zero),
            "n_mechanisms": int(self.n_mechanisms),
            "rigid_frequencies_rad_s": [float(w) for w in self.rigid_frequencies],
            "max_real_part": float(self.max_real_part),
        }


# -- matrices -----------------------------------------------------------------------------------
def rigid_basis(structure, q):
    """The six rigid motions of configuration ``q``: (ndof, 6) array.

    Columns: translations along x, y, z, then infinitesimal rotations
    ``e_k x (x_i - c)`` about the mass centre ``c``.
    """
    s = structure
    if s.dim != 3:
        raise ShapeError(f"structure must be 3-D, got dim = {s.dim}")
    X = np.asarray(q, dtype=float).reshape(-1, 3)
    r = X - s.centre_of_mass(q)
    cols = []
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        cols.append(np.tile(e, s.nnodes))
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        cols.append(np.cross(e, r).reshape(-1))
    return np.stack(cols, axis=1)


def damping_matrix(structure, q):
    """Linearized strain-rate damping matrix ``C = d f_damp / d v`` at ``q`` (sparse CSC).

    ``C = sum_e B_e^T diag(c_e) B_e`` over the element families with damping
    (tethers): the damping force of a velocity ``v`` is ``C v``.  A rigid
    rotation has zero strain rate, so ``C (Omega e_z x q) = 0`` and the same
    matrix acts on the rotating-frame velocity.
    """
    s = structure
    rows, cols, vals = [], [], []
    for g in s.groups:
        Xe = g.gather(q)
        E = g.strain(Xe)
        c = g.damping(E)
        if c is None or not np.any(c):
            continue
        Bm = g.strain_grad(Xe)
        Ce = np.einsum("eki,ek,ekj->eij", Bm, c, Bm)
        r = np.repeat(g.dofs[:, :, None], g.ndofe, axis=2)
        rows.append(r.ravel())
        cols.append(np.swapaxes(r, 1, 2).ravel())
        vals.append(Ce.ravel())
    n = s.ndof
    if not vals:
        return sp.csc_matrix((n, n))
    return sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(n, n))


def _operands(plant, q_eq, omega):
    """``(structure, q_eq, omega)`` from a SailPlant-like object or a Structure."""
    s = getattr(plant, "structure", None)
    if s is None:
        if hasattr(plant, "tangent") and hasattr(plant, "mass"):
            s = plant
        else:
            raise ParameterError(f"plant must be a SailPlant (with .structure, .x_eq, .omega) or a "
                                 f"Structure, got {type(plant).__name__}")
    if q_eq is None:
        x_eq = getattr(plant, "x_eq", None)
        if x_eq is None:
            raise ParameterError("q_eq must be given when plant is a Structure, got None")
        q_eq = np.asarray(x_eq, dtype=float)[:s.ndof]
    q_eq = np.asarray(q_eq, dtype=float).reshape(-1)
    if q_eq.shape != (s.ndof,) or not np.all(np.isfinite(q_eq)):
        raise ShapeError(f"q_eq must be {s.ndof} finite positions, got shape {q_eq.shape}")
    if omega is None:
        omega = getattr(plant, "omega", None)
        if omega is None:
            raise ParameterError("omega must be given when plant is a Structure, got None")
    omega = float(omega)
    if not (np.isfinite(omega) and omega >= 0):
        raise ParameterError(f"omega must be a finite rate >= 0 rad/s, got {omega!r}")
    if s.dim != 3:
        raise ShapeError(f"structure must be 3-D, got dim = {s.dim}")
    return s, q_eq, omega


def _scaled_matrices(s, q, omega, damping):
    """Mass-normalized ``K~ = M^-1/2 (K_T - Omega^2 M P) M^-1/2`` and ``G~ (+ C~)``."""
    d = 1.0 / np.sqrt(s.mass)
    D = sp.diags(d)
    K = s.tangent(q)
    K = 0.5 * (K + K.T)
    Pm = np.ones(s.ndof)
    Pm[2::3] = 0.0
    Kt = (D @ K @ D - sp.diags(omega * omega * Pm)).tocsc()
    # M^-1/2 (M [e_z]x) M^-1/2 = [e_z]x (isotropic lumped masses)
    Gt = (2.0 * omega) * spin_cross_matrix(s.nnodes)
    if damping:
        Gt = Gt + D @ damping_matrix(s, q) @ D
    return Kt.tocsc(), Gt.tocsc(), d


def spin_cross_matrix(nnodes):
    """``[e_z x]`` per node, ``(vx, vy, vz) -> (-vy, vx, 0)``: sparse (3 nnodes)-square CSC
    (the Coriolis operator of the frame spinning about +z, over the spin rate and twice)."""
    n = int(nnodes)
    ix, iy = 3 * np.arange(n), 3 * np.arange(n) + 1
    return sp.csc_matrix((np.concatenate([-np.ones(n), np.ones(n)]),
                          (np.concatenate([ix, iy]), np.concatenate([iy, ix]))),
                         shape=(3 * n, 3 * n))


def _eig_dense(Kt, Gt):
    n = Kt.shape[0]
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -Kt.toarray()
    A[n:, n:] = -Gt.toarray()
    lam, Z = sla.eig(A)
    return lam, Z[:n]


def _eig_shift_invert(Kt, Gt, sigma, k):
    n = Kt.shape[0]
    S = (Kt + sigma * Gt + sp.diags(np.full(n, sigma * sigma))).tocsc()
    lu = spla.splu(S)
    GsI = (Gt + sp.diags(np.full(n, sigma))).tocsr()

    def matvec(w):
        w = np.asarray(w).reshape(-1)
        a, b = w[:n], w[n:]
        x = lu.solve(-(b + GsI @ a))
        return np.concatenate([x, a + sigma * x])

    op = spla.LinearOperator((2 * n, 2 * n), matvec=matvec, dtype=float)
    mu, Z = spla.eigs(op, k=k, which="LM", ncv=min(2 * n, max(2 * k + 1, 40)), tol=1e-12,
                      maxiter=20000)
    return sigma + 1.0 / mu, Z[:n]


def spinning_modes(plant, n_modes=10, *, q_eq=None, omega=None, damping=False, method="auto",
                   sigma=None, rigid_tol=1e-4, zero_tol=1e-3, dense_max_dof=600):
    """Natural frequencies and mode shapes of the linearization about a spinning equilibrium.

    Parameters
    ----------
    plant : SailPlant or Structure
        A plant with ``.structure``, ``.x_eq`` and ``.omega`` (e.g.
        ``sailctrl.load_model("ikaros")``), or a 3-D
        :class:`~sailctrl.fem.Structure` with ``q_eq`` and ``omega`` given.
    n_modes : int
        Number of flexible modes to return (the lowest).
    q_eq : (ndof,) array, optional
        Equilibrium positions in the rotating frame (default ``plant.x_eq``).
    omega : float, optional
        Spin rate about +z, rad/s (default ``plant.omega``); 0 gives the
        ordinary problem ``K phi = w^2 M phi``.
    damping : bool
        Include the tethers' linearized strain-rate damping (complex
        eigenvalues; ``decay_rates`` and ``damping_ratios`` then meaningful).
    method : {"auto", "dense", "sparse"}
        ``"auto"``: dense up to ``dense_max_dof`` degrees of freedom,
        shift-invert Arnoldi above.
    sigma : float, optional
        Real shift of the sparse solver, rad/s (default ``-0.05 Omega``, or a
        small fraction of the stiffness scale at zero spin); the modes
        nearest to it are found first.
    rigid_tol : float
        A mode is rigid when ``1 - rigid_content <= rigid_tol``.
    zero_tol : float
        A mode has zero frequency when ``|s| <= zero_tol * Omega`` (at zero
        spin: ``|s| <= 1e-6 w_max``, ``w_max = sqrt(max diag(M^-1 K_T))`` the
        stiffest local frequency, well above the round-off of the Jordan pairs
        at zero).  Rigid zero modes are counted in ``n_zero``, non-rigid ones
        (mechanisms, e.g. nodes held by slack elements only) in
        ``n_mechanisms``.
    dense_max_dof : int

    Returns
    -------
    SpinningModes

    Raises
    ------
    ParameterError
        Bad ``n_modes``, ``method``, ``omega``, ``sigma`` or tolerances.
    ConvergenceError
        When the sparse solver cannot find ``n_modes`` flexible modes.

    Examples
    --------
    >>> plant = sailctrl.load_model("ikaros", **{"mesh.n": 3})   # doctest: +SKIP
    >>> m = spinning_modes(plant, n_modes=6)                      # doctest: +SKIP
    >>> m.frequencies / plant.omega                               # doctest: +SKIP
    """
    if isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer)) or n_modes < 1:
        raise ParameterError(f"n_modes must be an integer >= 1, got {n_modes!r}")
    if method not in ("auto", "dense", "sparse"):
        raise ParameterError(f"method must be 'auto', 'dense' or 'sparse', got {method!r}")
    for name, val in (("rigid_tol", rigid_tol), ("zero_tol", zero_tol)):
        if not (np.isfinite(val) and 0 < val < 1):
            raise ParameterError(f"{name} must be in (0, 1), got {val!r}")
    s, q, omega = _operands(plant, q_eq, omega)
    n = s.ndof
    if n_modes > n - 6:
        raise ParameterError(f"n_modes must be at most ndof - 6 = {n - 6}, got {n_modes!r}")
    Kt, Gt, d = _scaled_matrices(s, q, omega, damping)
    wmax = float(np.sqrt(max(np.max(np.abs(Kt.diagonal())), 1e-300)))
    zero_thr = zero_tol * omega if omega > 0 else 1e-6 * wmax
    if sigma is None:
        sigma = -0.05 * omega if omega > 0 else -1e-4 * wmax
    sigma = float(sigma)
    if not np.isfinite(sigma) or sigma == 0.0:
        raise ParameterError(f"sigma must be a finite nonzero shift (rad/s), got {sigma!r}")
    # M-orthonormal rigid basis in the scaled coordinates p = M^(1/2) dq
    Rb = rigid_basis(s, q) / d[:, None]
    Qr, _ = np.linalg.qr(Rb)
    use_dense = method == "dense" or (method == "auto" and n <= dense_max_dof)
    k = min(2 * (n_modes + 10), 2 * n - 2)
    attempts = 0
    while True:
        if use_dense:
            lam, P = _eig_dense(Kt, Gt)
        else:
            lam, P = _eig_shift_invert(Kt, Gt, sigma, k)
        res = _classify(lam, P, Qr, d, zero_thr, rigid_tol)
        if len(res["flex"]) >= n_modes or use_dense:
            break
        attempts += 1
        if attempts > 4 or k >= 2 * n - 2:
            raise ConvergenceError(
                f"spinning_modes: shift-invert found only {len(res['flex'])} flexible modes of the "
                f"n_modes = {n_modes} asked for among {k} eigenvalues near sigma = {sigma:g} "
                f"rad/s; "
                f"use method='dense' or a smaller n_modes")
        k = min(2 * k, 2 * n - 2)
    flex = res["flex"][:n_modes]
    if len(flex) < n_modes:
        raise ConvergenceError(f"spinning_modes: only {len(flex)} flexible modes exist below the "
                               f"rigid ones, n_modes = {n_modes} asked for")
    lam_f = np.array([lam[i] for i in flex])
    shapes = np.stack([res["phi"][i] for i in flex], axis=1)
    content = np.array([res["content"][i] for i in flex])
    decay = -lam_f.real
    zeta = decay / np.maximum(np.abs(lam_f), 1e-300)
    rig = np.sort(np.array([abs(lam[i].imag) if i not in res["zero"] else 0.0
                            for i in res["rigid"]]))
    w = np.array([abs(lam[i].imag) if i not in res["zero"] else 0.0 for i in flex])
    max_re = 0.0 if damping else float(np.max(np.abs(lam_f.real)))
    return SpinningModes(omega=omega, frequencies=w, frequencies_hz=w / (2 * np.pi), shapes=shapes,
                         rigid_content=content, decay_rates=decay, damping_ratios=zeta,
                         rigid_frequencies=rig, n_rigid=len(rig), n_zero=res["n_zero"],
                         n_mechanisms=res["n_mechanisms"], ndof=n,
                         method="dense" if use_dense else "shift-invert", max_real_part=max_re,
                         info={"sigma": sigma, "eigenvalues_computed": int(lam.size),
                               "zero_threshold": zero_thr})


def _classify(lam, P, Qr, d, zero_thr, rigid_tol):
    """Split eigenvalues into zero, rigid and flexible modes (one per conjugate pair)."""
    def shape(i):
        p = P[:, i] / np.linalg.norm(P[:, i])
        c = min(float(np.linalg.norm(Qr.T @ p) ** 2), 1.0)
        x = d * p                                    # physical coordinates, phi^H M phi = 1
        j = int(np.argmax(np.abs(x)))
        return x * (abs(x[j]) / x[j]), c

    zero = [i for i in range(lam.size) if abs(lam[i]) <= zero_thr]
    # one representative of each conjugate pair (Im s > 0); the zero eigenvalues come in
    # (Jordan) pairs too: keep the smaller half of the rigid ones and of the others
    keep = [i for i in range(lam.size) if i not in zero and lam[i].imag > 0]
    phi, content = {}, {}
    for i in keep + zero:
        phi[i], content[i] = shape(i)
    zr = sorted([i for i in zero if 1.0 - content[i] <= rigid_tol], key=lambda i: abs(lam[i]))
    zm = sorted([i for i in zero if 1.0 - content[i] > rigid_tol], key=lambda i: abs(lam[i]))
    zr, zm = zr[:(len(zr) + 1) // 2], zm[:(len(zm) + 1) // 2]
    rigid = [i for i in keep if 1.0 - content[i] <= rigid_tol] + zr
    flex = sorted([i for i in keep if 1.0 - content[i] > rigid_tol] + zm,
                  key=lambda i: abs(lam[i].imag))
    return {"zero": set(zr + zm), "n_zero": len(zr), "n_mechanisms": len(zm), "rigid": rigid,
            "flex": flex, "phi": phi, "content": content}
