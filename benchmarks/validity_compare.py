"""Reduced models' amplitude sweeps side by side: results of ``benchmarks/validity.py``.

Each result file is one reduced model swept over pulse torques and initial nutations against
one truth (``validity.py --set ... --out FILE``).  Drawn per group (pulses, nutations) against
amplitude: the hub rates' worst-axis NRMSE (solid) and the transverse rate's (wx, dashed),
with the issue's 2 % line, and the nutation period - the truth's once, each model's from its
mean frequency error - so that where a model leaves 2 % can be read against where the truth's
backbone bends.

Run: ``python benchmarks/validity_compare.py RESULT.json [RESULT.json ...] --labels A B ...
--figure PNG`` (session 26: ``results/validity_taut_condensed.json`` and
``results/validity_taut_input_shapes.json`` -> ``docs/figures/validity_taut_compare.png``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _groups(rows):
    out = {}
    for r in rows:
        out.setdefault(r["group"], []).append(r)
    return out


def plot(results, labels, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = list(_groups(results[0]["rows"]))
    fig, axs = plt.subplots(2, len(names), figsize=(5.0 * len(names), 7.6), squeeze=False)
    for j, g in enumerate(names):
        ax, bx = axs[0, j], axs[1, j]
        truth_drawn = False
        for k, (res, lab) in enumerate(zip(results, labels)):
            rs = _groups(res["rows"]).get(g, [])
            a = [r["amplitude"] for r in rs]
            col = f"C{k}"
            ax.semilogy(a, [100 * r["model"] for r in rs], "o-", color=col,
                        label=f"{lab}: worst axis")
            if all("model_axes" in r for r in rs):
                ax.semilogy(a, [100 * r["model_axes"][0] for r in rs], "s--", color=col,
                            label=f"{lab}: wx")
            per = [np.nan if r.get("period_truth_s") is None or r.get("frequency_error_model")
                   is None else r["period_truth_s"] / (1.0 + r["frequency_error_model"])
                   for r in rs]
            if not truth_drawn:
                bx.plot(a, [r.get("period_truth_s") or np.nan for r in rs], "k.-",
                        label="truth")
                truth_drawn = True
            bx.plot(a, per, "o-", color=col, label=lab)
        ax.axhline(2.0, color="k", lw=0.8)
        ax.set_title(g, fontsize=10)
        ax.set_ylabel("hub-rate NRMSE over the run, %")
        ax.legend(fontsize=7)
        bx.set_xlabel("pulse torque, N m (10 s)" if "pulse" in g else "initial nutation, deg")
        bx.set_ylabel("nutation period (transverse hub rate), s")
        bx.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+", help="result files of validity.py")
    ap.add_argument("--labels", nargs="+", default=None,
                    help="one per result (default: the files' names)")
    ap.add_argument("--figure", default=str(ROOT / "docs" / "figures" / "validity_compare.png"))
    args = ap.parse_args(argv)
    labels = args.labels or [Path(p).stem for p in args.results]
    if len(labels) != len(args.results):
        raise SystemExit(f"validity_compare: --labels needs one label per result "
                         f"({len(args.results)}), got {len(labels)}")
    results = [json.loads(Path(p).read_text()) for p in args.results]
    plot(results, labels, Path(args.figure))


if __name__ == "__main__":
    main()
