"""Every figure the commands write (matplotlib, Agg backend, PNG).

Each function takes plain arrays, draws one publication-style figure (axes
with units, legend, grid) and saves it to ``path``; it returns the path.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["hankel_values", "response_comparison", "time_series"]


def _save(fig, path):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def hankel_values(hsv, path, *, order=None, reference=None, reference_label="published",
                  title="Hankel values"):
    """Normalized Hankel values (sum to one), log scale, the kept ones highlighted.

    Parameters
    ----------
    hsv : array_like
        Hankel values, descending (any scale; normalized here).
    order : int, optional
        Number kept by the reduced model (shaded).
    reference : array_like, optional
        Published normalized values to compare with (markers).
    """
    hsv = np.asarray(hsv, dtype=float)
    norm = hsv / hsv.sum()
    k = np.arange(1, len(hsv) + 1)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    colors = ["tab:blue" if order is None or i < order else "tab:gray" for i in range(len(hsv))]
    ax.bar(k, norm, color=colors, label="empirical (this run)")
    if reference is not None:
        ref = np.asarray(reference, dtype=float)
        ax.plot(np.arange(1, len(ref) + 1), ref, "o", color="tab:red", ms=7,
                label=reference_label)
    ax.set_yscale("log")
    ax.set_xlabel("index $i$")
    ax.set_ylabel(r"normalized Hankel value $\sigma_i / \sum_j \sigma_j$ [-]")
    ax.set_xticks(k)
    if order is not None:
        ax.axvline(order + 0.5, color="k", ls="--", lw=1, label=f"truncation (order {order})")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.set_ylim(top=3.0)
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    return _save(fig, path)


def response_comparison(t, full, reduced, path, *, ylabel, title, xlabel="time [s]",
                        full_label="full order"):
    """One output: the full response and those of reduced models.

    Parameters
    ----------
    t : array (N,)
    full : array (N,)
    reduced : dict label -> array (N,)
    """
    fig, ax = plt.subplots(figsize=(7.0, 4.0))
    ax.plot(t, full, color="k", lw=2.0, label=full_label)
    styles = ["--", "-.", ":", (0, (5, 1))]
    for i, (label, y) in enumerate(reduced.items()):
        ax.plot(t[: len(y)], y, ls=styles[i % len(styles)], lw=1.5, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_xlim(t[0], t[-1])
    return _save(fig, path)


def time_series(t, series, path, *, ylabels, title, xlabel="time [s]"):
    """Stacked panels, one per entry of ``series`` (a dict label -> array or dict of arrays)."""
    fig, axes = plt.subplots(len(series), 1, figsize=(7.0, 2.2 * len(series)), sharex=True,
                             squeeze=False)
    for ax, (name, data), ylabel in zip(axes[:, 0], series.items(), ylabels):
        if isinstance(data, dict):
            for label, y in data.items():
                ax.plot(t[: len(y)], y, label=label)
            ax.legend(fontsize=8)
        else:
            ax.plot(t, data)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel(xlabel)
    axes[0, 0].set_title(title)
    return _save(fig, path)
