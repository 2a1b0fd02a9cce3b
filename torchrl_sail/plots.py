"""Figures of the paper's experiments, written atomically as PNG files."""
from __future__ import annotations

import io

from .utils.io import atomic_write_bytes

__all__ = ["plot_fig1"]


def _save(fig, path: str) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def plot_fig1(results: dict, path: str) -> None:
    """Fig. 1: (a) soft counts of the optimal action, (b) score +- 2 sigma, (c) learning curve."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pols = results["policies"]
    history = results.get("history") or []
    ncols = 3 if history else 2
    fig, axes = plt.subplots(1, ncols, figsize=(4.2 * ncols, 3.6))
    ax = axes[0]
    names = [n for n in ("supervised", "sail") if n in pols]
    ref = pols[names[0]]
    width = 0.8 / (len(names) + 1)
    for i, (label, key, chance) in enumerate((("all states", "optimal_action_mass_all", None),
                                              ("visited states", "optimal_action_mass_visited", None))):
        for j, n in enumerate(names):
            ax.bar(i + j * width, pols[n][key], width, label=n if i == 0 else None, color=f"C{j}")
        ch = ref["chance_all"] if i == 0 else max(p["chance_visited"] for p in pols.values())
        ax.bar(i + len(names) * width, ch, width, label="chance" if i == 0 else None, color="0.7")
    ax.set_xticks([i + width * len(names) / 2 for i in range(2)], ["all states", "visited states"])
    ax.set_ylabel("sum of pi(optimal action | s)")
    ax.set_title("(a) agreement with the optimal policy")
    ax.legend(fontsize=8)
    ax = axes[1]
    order = [n for n in ("supervised", "sail", "optimal") if n in pols]
    means = [pols[n]["score_mean"] for n in order]
    errs = [2 * pols[n]["score_std"] for n in order]
    ax.bar(order, means, yerr=errs, capsize=6, color=[f"C{i}" for i in range(len(order))])
    ax.set_ylabel(f"score (+- 2 sigma), {pols[order[0]]['episodes']} episodes")
    ax.set_title("(b) score")
    if history:
        ax = axes[2]
        its = [h["iteration"] for h in history]
        ax.plot(its, [h["score_exact"] for h in history], label="SAIL (exact expected score)")
        ax.axhline(pols["optimal"]["score_exact"], color="k", ls="--", label="optimal")
        ax.axhline(pols["supervised"]["score_exact"], color="C0", ls=":", label="supervised")
        ax.set_xlabel("iteration")
        ax.set_title("(c) learning curve")
        ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
