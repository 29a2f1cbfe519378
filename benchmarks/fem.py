"""Finite-element engine benchmark: energy-momentum step cost vs DOF count.

For square membrane grids (tension-field CST, one edge fixed, the
``membrane_grid`` generator) of growing size, a corner is displaced and
released and the energy-momentum integrator runs a fixed number of steps.
Printed per mesh: DOFs, time per step, Newton iterations per step, time per
Newton iteration, and the speed-up of the vectorized internal-force
evaluation over a plain per-element Python loop over the same kernel.

Run: ``python benchmarks/fem.py [--sizes 5 10 20 40] [--steps 50]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import sailctrl
from sailctrl.fem.backend import NUMPY
from sailctrl.fem.membrane import membrane_force


def loop_force(g, q):
    """Internal force of a membrane family by a per-element Python loop (the baseline)."""
    f = np.zeros(q.size)
    Xe = g.gather(q)
    for e in range(g.nel):
        x = [[float(Xe[e, a, d]) for d in range(g.dim)] for a in range(3)]
        G = [[float(g.G[e, a, i]) for i in range(2)] for a in range(3)]
        with np.errstate(divide="ignore", invalid="ignore"):
            fe = membrane_force(NUMPY, x, G, g.V[e], g.Em[e], g.nu[e], g.wrinkling[e])
        f[g.dofs[e]] += np.array(fe, dtype=float).reshape(-1)
    return f


def vector_force(g, q):
    fe = g.element_forces(q)
    return np.bincount(g.dofs.ravel(), fe.ravel(), minlength=q.size)


def best_time(fun, repeat=5, number=1):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(number):
            fun()
        best = min(best, (time.perf_counter() - t) / number)
    return best


def run(sizes, steps, dt):
    rows = []
    for n in sizes:
        plant = sailctrl.load_model("membrane10", **{"membrane.nx": n, "membrane.ny": n,
                                                     "simulation.dt": dt})
        s = plant.structure
        g = s.group("membrane")
        x0 = plant.meta["x0_excited"]
        integ = plant.integrator
        t = time.perf_counter()
        res = integ.integrate(x0, steps * dt, dt)
        wall = time.perf_counter() - t
        iters = int(res.newton_iterations.sum())
        q = res.x[-1, :s.ndof]
        assert np.allclose(loop_force(g, q), vector_force(g, q), rtol=1e-12,
                           atol=1e-12 * np.abs(vector_force(g, q)).max())
        tv = best_time(lambda: vector_force(g, q), number=20)
        tl = best_time(lambda: loop_force(g, q), repeat=3)
        rows.append((n, s.ndof, g.nel, wall / steps * 1e3, iters / steps, wall / max(iters, 1) * 1e3,
                     tv * 1e3, tl * 1e3, tl / tv, res.step_cuts))
    head = ("mesh", "DOF", "elements", "ms/step", "Newton/step", "ms/iteration", "force vec ms",
            "force loop ms", "loop/vec", "cuts")
    print(f"energy-momentum integration of membrane grids, {steps} steps of {dt:g} s "
          f"(corner displaced 0.5 mm and released)")
    print(" | ".join(f"{h:>13}" for h in head))
    for r in rows:
        print(" | ".join([f"{r[0]:>10}x{r[0]:<2}", f"{r[1]:>13d}", f"{r[2]:>13d}"]
                         + [f"{v:>13.3f}" for v in r[3:9]] + [f"{r[9]:>13d}"]))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[5, 10, 20, 40])
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--dt", type=float, default=2e-5)
    args = ap.parse_args(argv)
    run(args.sizes, args.steps, args.dt)


if __name__ == "__main__":
    main()
