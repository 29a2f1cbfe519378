"""The stages of :func:`~sailctrl.reduction.hub_pipeline.hub_frame_reduction`, one function each.

:func:`training_snapshots` (the controllability runs, cached, and their hub- or film-frame
displacements), :func:`pod_basis` (mass-weighted POD), :func:`balanced_basis` (empirical
gramians in the POD subspace and their balancing), :func:`hyper_reduce` (ECSW of the elastic
forces and of the solar pressure), :func:`quadratic_shapes` (the second-order shapes of a
quadratic manifold) and :func:`input_shape_basis` (the film's quasi-static response to each hub
torque, appended to the basis).  Each takes arrays and returns arrays and a small ``info`` dict; the
pipeline strings them together and builds the model.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import OrderError, ParameterError
from ..gramians import _trapezoid_weights
from ..runcache import run_cached
from .floating import hub_frame
from .hub_runs import (COMPARED, _task, body_frame_displacements, film_frame_displacements,
                       full_run)

__all__ = ["equilibrium_frame", "training_snapshots", "pod_basis", "balanced_basis",
           "hyper_reduce", "quadratic_shapes", "input_shape_basis"]


def equilibrium_frame(plant, hub):
    """Hub-frame equilibrium of a plant: ``(rho_eq, omega_eq, m_node, R_eq)`` -- the nodes in the
    hub frame (the hub's at their reference positions), the body rates, the nodal masses and
    the hub's rotation (body -> inertial) at ``plant.x_eq``; ``hub`` the hub's nodes
    (:func:`~sailctrl.reduction.floating.hub_nodes`)."""
    s = plant.structure
    nd = s.ndof
    m_node = np.asarray(s.mass, dtype=float).reshape(-1, 3)[:, 0]
    x = np.asarray(plant.x_eq, dtype=float)
    P, V = x[:nd].reshape(-1, 3), x[nd:].reshape(-1, 3)
    ref = np.asarray(s.X, dtype=float)[hub]
    R, x_o, v_o, om = hub_frame(P[hub], V[hub], ref, m_node[hub])
    rho = (P - x_o) @ R
    rho[hub] = ref                           # the hub is the frame (rigid to the links' stretch)
    return rho, om, m_node, R


def training_snapshots(plant, digest, magnitude, t_train, dt, frame, rho_eq, hub, m_node,
                       cache, executor, progress, run_budget_s):
    """The training runs (a torque impulse ``+-magnitude`` about each hub axis) and their
    displacements in the ``frame`` (``"film"`` or ``"hub"``).

    Returns ``(runs, D, Rhos, tilt)``: the runs (in the order axis 0 +, axis 0 -, ...), the
    stacked displacement snapshots (S x ndof, hub rows zero), the hub-frame configurations per
    run and the film's largest tilt per run (rad; empty for the hub frame).
    """
    # hub torques only: reflectivity inputs (solar pressure, ~1e-4 N m) enter the model
    # through the projected SRP kernel; their responses would not register in the snapshots
    scen = [{"type": "impulse", "axis": i, "magnitude": sg * magnitude}
            for i in range(plant.structure.ninputs) for sg in (1.0, -1.0)]
    runs = run_cached(full_run, [_task(plant, digest, sc, t_train, dt, 1, run_budget_s)
                                 for sc in scen], cache, executor, progress, "training runs")
    bad = [sc for sc, r in zip(scen, runs) if int(r["status"]) != 0]
    if bad:
        raise ParameterError(f"training run {bad[0]} failed: {runs[scen.index(bad[0])]['message']}")
    Ds, Rhos, tilt = [], [], []
    for r in runs:
        if frame == "film":
            D, Rh, ang = film_frame_displacements(r["x"], rho_eq, hub, m_node)
            tilt.append(ang.max())
        else:
            D, Rh = body_frame_displacements(r["x"], rho_eq, hub, m_node)
        Ds.append(D)
        Rhos.append(Rh)
    return runs, np.vstack(Ds), Rhos, tilt


def pod_basis(D, mq, hub, order):
    """Mass-weighted POD of the snapshots ``D`` (rows): ``(Phi_all, sv, rank)`` with
    ``Phi_all^T M Phi_all = I`` over the ``rank`` shapes, hub rows zero."""
    sq = np.sqrt(mq)
    U, sv, _ = np.linalg.svd((D * sq).T, full_matrices=False)
    rank = int(np.sum(sv > 1e-10 * sv[0])) if sv.size and sv[0] > 0 else 0
    if rank < order:
        raise OrderError(f"order {order} exceeds the rank {rank} of the training snapshots; "
                         "lower order or add training runs")
    Phi_all = U[:, :rank] / sq[:, None]                     # Phi^T M Phi = I
    Phi_all[(np.array(hub)[:, None] * 3 + np.arange(3)).ravel()] = 0.0
    return Phi_all, sv, rank


def balanced_basis(plant, digest, runs, D, Phi_all, order, mq, R_eq, *, n_obs, t_obs, dt,
                   magnitude, obs_scale, cache, executor, progress, run_budget_s):
    """Empirical gramians of positions in the span of the first ``n_obs`` POD shapes and the
    ``order`` leading balanced shapes (module docstring of
    :mod:`~sailctrl.reduction.hub_pipeline`, step 3).

    Returns ``(basis, hsv, info, obs_seconds)``: the mass-orthonormal basis, the Hankel values
    (descending), the stage's report and the wall time of the observability runs.
    """
    rank = Phi_all.shape[1]
    if not order <= n_obs <= rank:
        raise OrderError(f"n_obs must be between order ({order}) and the POD rank ({rank}), "
                         f"got {n_obs}")
    Phi = Phi_all[:, :n_obs]
    A = (D * mq) @ Phi                                   # modal displacements, S x n_obs
    W_t = np.concatenate([_trapezoid_weights(len(runs[0]["t"]), dt)] * len(runs))
    Wc = (A * W_t[:, None]).T @ A / (2 * magnitude ** 2)   # 2 rotations (+-)
    yi = [plant.output_labels.index(c) for c in COMPARED if c in plant.output_labels]
    Ytr = np.vstack([r["y"][:, yi] for r in runs])
    y_scale = np.sqrt(np.mean((Ytr - Ytr.mean(0)) ** 2, axis=0))
    y_scale[y_scale == 0] = 1.0
    t0 = time.perf_counter()
    obs = []
    cj = []
    a_rms = np.sqrt(np.mean(A ** 2, axis=0))
    for j in range(n_obs):
        shape = Phi[:, j].reshape(-1, 3)
        c = obs_scale * float(a_rms[j])
        cj.append(c)
        for sg in (1.0, -1.0):
            dx = (sg * c * shape @ R_eq.T).reshape(-1)     # body-frame shape, inertial axes
            obs.append({"type": "mode", "index": j, "sign": sg, "scale": c, "_dx": dx})
    oruns = run_cached(full_run, [_task(plant, digest, sc, t_obs, dt, 10 ** 9, run_budget_s)
                                  for sc in obs], cache, executor, progress,
                       "observability runs")
    bad = [j for j, r in enumerate(oruns) if int(r["status"]) != 0]
    if bad:
        sc = obs[bad[0]]
        raise ParameterError(
            f"observability run along POD shape {sc['index'] + 1} (sign {sc['sign']:+g}, "
            f"scale {sc['scale']:.3g}) failed: {oruns[bad[0]]['message']}; lower obs_scale "
            f"or n_obs, or give the runs more time (run_budget_s)")
    obs_seconds = time.perf_counter() - t0
    y_eq = np.asarray(plant.outputs(plant.x_eq))[yi]
    wo_t = _trapezoid_weights(len(oruns[0]["t"]), dt)
    Wo = np.zeros((n_obs, n_obs))
    Z = []
    for j in range(n_obs):
        # +- pair: the difference halves the even (quadratic) part of the response
        yp = (oruns[2 * j]["y"][:, yi] - y_eq) / y_scale
        ym = (oruns[2 * j + 1]["y"][:, yi] - y_eq) / y_scale
        Z.append((yp, ym))
    for i in range(n_obs):
        for j in range(i, n_obs):
            v = sum(float(np.sum(wo_t[:, None] * Z[i][k] * Z[j][k])) for k in (0, 1))
            Wo[i, j] = Wo[j, i] = v / (2 * cj[i] * cj[j])
    Lc = np.linalg.cholesky(Wc + 1e-14 * np.trace(Wc) * np.eye(n_obs))
    ew, ev = np.linalg.eigh(Wo)
    Lo = ev * np.sqrt(np.clip(ew, 0, None))
    Uh, hs, Vh = np.linalg.svd(Lo.T @ Lc)
    T = Lc @ Vh.T[:, :order] / np.sqrt(np.where(hs[:order] > 0, hs[:order], 1.0))
    basis = _mass_orthonormal(Phi @ T, mq)
    info = dict(n_obs=n_obs, t_obs=t_obs, obs_scale=obs_scale,
                obs_perturbation_max_m=[float(c * np.max(np.linalg.norm(
                    Phi[:, j].reshape(-1, 3), axis=1))) for j, c in enumerate(cj)],
                output_scales=dict(zip([plant.output_labels[i] for i in yi],
                                       y_scale.tolist())))
    return basis, hs, info, obs_seconds


def hyper_reduce(plant, basis, D, Rhos, runs, rho_eq, hub, m_node, *, frame, hyper, hyper_srp,
                 linear_groups, hyper_tol, n_snapshots):
    """ECSW of the elastic forces (hub frame: every group; film frame: the film-internal groups
    left nonlinear) and, with solar pressure on in the film frame, of the pressure's triangles,
    on ``n_snapshots`` training configurations evenly over the samples.

    Returns ``(hy, srp_hy, info)`` (either ECSW None where not sampled; ``info`` has ``ecsw`` /
    ``srp_ecsw`` where they are).
    """
    from .hyper import ecsw
    s = plant.structure
    hy, srp_hy, info = None, None, {}
    # the ECSW's training configurations: n_snapshots evenly over all training samples
    pick = np.linspace(0, len(D) - 1, min(n_snapshots, len(D))).round().astype(int)
    if hyper and frame == "hub":
        hy = ecsw(s, basis, np.vstack(Rhos)[pick].T, tol=hyper_tol)
        info["ecsw"] = {"selected": hy.n_selected, "elements": hy.n_elements,
                        "residual": hy.residual, "tol": hyper_tol}
    elif hyper and frame == "film":
        # the film-internal groups left nonlinear (the membrane, with linear_groups=()) are
        # sampled on film-frame configurations with the film-frame shapes; the tethers stay whole
        from .film_frame import default_linear_groups, film_frame_basis, film_reference
        lin = default_linear_groups(s) if linear_groups is None else tuple(linear_groups)
        film, _, r = film_reference(rho_eq, hub, m_node)
        in_film = np.isin(np.arange(s.nnodes), film)
        sampled = [g.name for g in s.groups if g.name not in lin and in_film[g.conn].all()]
        if sampled:
            Phi_f = film_frame_basis(basis, r, film, m_node)
            hy = ecsw(s, Phi_f, r.reshape(-1)[:, None] + D[pick].T, tol=hyper_tol,
                      groups=sampled)
            info["ecsw"] = {"selected": hy.n_selected, "elements": hy.n_elements,
                            "residual": hy.residual, "tol": hyper_tol, "groups": sampled}
    if hyper_srp and frame == "film" and getattr(plant, "srp", None) is not None:
        # the pressure's triangles, sampled on the same configurations and the sunlight
        # the hub saw in them (sailctrl.reduction.srp_hyper)
        srp_hy = _srp_hyper(plant, basis, rho_eq, hub, m_node, np.vstack(Rhos)[pick],
                            np.vstack([r["y"] for r in runs])[pick], hyper_tol)
        info["srp_ecsw"] = srp_hy.describe()
    return hy, srp_hy, info

def _srp_hyper(plant, basis, rho_eq, hub, m_node, configs, outputs, tol):
    """:func:`~sailctrl.reduction.srp_hyper.srp_ecsw` of a plant's solar pressure on hub-frame
    configurations (rows of ``configs``) with the plant's outputs in them (the hub
    quaternion gives the sunlight in the hub frame)."""
    from .film_frame import _cayley_vector, film_frame_basis, film_frame_fit, film_reference
    from .floating import quat_to_matrix
    from .srp_hyper import srp_ecsw
    film, c, r = film_reference(rho_eq, hub, m_node)
    Phi_f = film_frame_basis(basis, r, film, m_node)
    mq = np.repeat(m_node, 3)
    qi = [plant.output_labels.index(f"q{i}") for i in range(4)]
    samples = []
    for rho, y in zip(configs, outputs):
        R, sf = film_frame_fit(rho.reshape(-1, 3), r, film, m_node, c)
        d = sf - r
        d[hub] = 0.0
        q = np.asarray(y, dtype=float)[qi]
        Rb = np.asarray(quat_to_matrix(q / np.linalg.norm(q)), dtype=float)
        samples.append((_cayley_vector(R), Phi_f.T @ (mq * d.reshape(-1)), Rb.T @ plant.srp.sun))
    return srp_ecsw(plant.srp, rho_eq, hub, m_node, Phi_f, samples, tol=tol)


def _tip_outputs(plant, rho_eq, hub):
    geo = getattr(plant, "geometry", None)
    if geo is None or not hasattr(geo, "tip"):
        return []
    centre = plant.structure.rigid_bodies[0].centre_node
    return [(f"tip{i + 1}_w", int(n), (0.0, 0.0, 1.0), float(rho_eq[centre, 2]))
            for i, n in enumerate(geo.tip)]


def _mass_orthonormal(B, mq):
    """Columns of ``B`` made orthonormal in the mass inner product (``B^T M B = I``)."""
    sq = np.sqrt(mq)
    Q, r = np.linalg.qr(sq[:, None] * B)
    keep = np.abs(np.diag(r)) > 1e-12 * np.abs(np.diag(r)).max()
    return Q[:, keep] / sq[:, None]


def quadratic_shapes(rom, structure, runs, D, omega_eq, ridge, rank):
    """Second-order shapes of a quadratic manifold for a film-frame model ``rom`` from the
    training runs (``+-`` pairs per input, their film-frame snapshots stacked in ``D``),
    in the film's plane (normal: the spin axis); ``(Psi2, info)``."""
    from .film_frame import film_reference, film_rotation_fields
    from .manifold import fit_quadratic_manifold
    n = len(runs[0]["t"])
    pairs = [(D[2 * i * n:(2 * i + 1) * n], D[(2 * i + 1) * n:(2 * i + 2) * n])
             for i in range(len(runs) // 2)]
    film, _, r = film_reference(rom.rho_eq, rom.hub, rom.m_node)
    psi2, fit = fit_quadratic_manifold(
        pairs, rom.V, np.repeat(rom.m_node, 3),
        rotations=film_rotation_fields(r, film, structure.nnodes), ridge=ridge,
        normal=np.asarray(omega_eq, dtype=float), rank=rank)
    return psi2, {"kind": "quadratic", "ridge": ridge, **fit}


def input_shape_basis(structure, basis, rho_eq, omega_eq, hub, m_node, axes):
    """The basis with, for each hub torque axis, the film's quasi-static deformation under the
    inertial load of a unit angular acceleration about it (a load-dependent Ritz vector).

    With the hub held, the film's stiffness about the spinning equilibrium, ``K_T(rho_eq)``
    less the centrifugal ``m (|omega|^2 I - omega omega^T)`` per node, is solved against the
    d'Alembert load ``-m_i (a x r_i)`` (``r_i`` about the film's mass centre); the film's
    rigid motion (mass-weighted least squares on its six rigid fields) is removed and the
    rest made mass-orthonormal to the basis.  These carry the film's in-plane compliance
    under the hub's torques, which position-balanced shapes of the training runs rank low
    because it moves little: on the pretensioned sail the six balanced shapes hold 1 % of
    the hub-film twist mode's deformation (the model's twist 0.36 % too fast), the shape of
    ``a = z`` 97.6 % (README "Session 25").

    Returns ``(basis, info)``: the augmented basis (``ndof x (k + added)``) and
    ``{"axes": [...], "added": n, "in_basis_before": [...]}`` (the fraction of each shape's
    mass-weighted norm the basis already held; a shape it held to 1 - 1e-8 is not added).
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spl

    from .film_geometry import film_reference, film_rotation_fields
    from .manifold import mass_projected_out
    nn = structure.nnodes
    rho = np.asarray(rho_eq, dtype=float).reshape(nn, 3)
    w = np.asarray(omega_eq, dtype=float)
    K = structure.tangent(rho.reshape(-1))
    K = 0.5 * (K + K.T)
    Kc = (K - sp.kron(sp.diags(m_node), sp.csr_matrix(w @ w * np.eye(3) - np.outer(w, w))))
    film, _, r = film_reference(rho, hub, m_node)             # r about the film's mass centre
    fd = (film[:, None] * 3 + np.arange(3)).ravel()
    Kc = Kc.tocsr()
    try:
        lu = spl.splu(Kc[fd][:, fd].tocsc())
    except RuntimeError as exc:
        raise ParameterError(f"input_shapes: the film's stiffness with the hub held is singular "
                             f"at the equilibrium ({exc}); give input_shapes=False") from None
    mq = np.repeat(m_node, 3)
    moves = np.zeros((nn, 3, 3))
    moves[film] = np.eye(3)
    rigid = np.hstack([moves.reshape(-1, 3),                   # the film's translations
                       film_rotation_fields(r, film, nn)])     # and rotations
    cols, held = [np.asarray(basis, dtype=float)], []
    for a in axes:
        a = np.asarray(a, dtype=float)
        d = np.zeros((structure.ndof, 1))
        d[fd, 0] = lu.solve(-(m_node[film][:, None] * np.cross(a / np.linalg.norm(a),
                                                              r[film])).reshape(-1))
        d = mass_projected_out(d, rigid, mq)                   # the film's deformation
        n0 = float(np.sqrt(d[:, 0] @ (mq * d[:, 0])))
        d = mass_projected_out(d, np.hstack(cols), mq)         # mass-orthogonal to the basis
        n1 = float(np.sqrt(d[:, 0] @ (mq * d[:, 0])))
        held.append(float(1.0 - (n1 / n0) ** 2) if n0 > 0 else 1.0)
        if n0 > 0 and n1 > 1e-4 * n0:
            cols.append(d / n1)
    out = np.hstack(cols)
    return out, {"axes": [np.asarray(a, float).tolist() for a in axes],
                 "added": out.shape[1] - cols[0].shape[1], "in_basis_before": held}
