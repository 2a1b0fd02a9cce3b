"""Figures of the racetrack and walker runs (paper Figs. 1 and 3), written atomically as PNG files."""
from __future__ import annotations

import io

from ..utils.io import atomic_write_bytes

__all__ = ["plot_fig1", "plot_fig3"]


def _save(fig, path: str) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def plot_fig1(results: dict, path: str) -> None:
    """Fig. 1: (a) soft counts of the optimal action, (b) return +- 2 sigma, (c) learning curve."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pols = results["policies"]
    history = results.get("history") or []
    ncols = 3 if history else 2
    fig, axes = plt.subplots(1, ncols, figsize=(4.2 * ncols, 3.6))
    ax = axes[0]
    names = [n for n in ("supervised", "sail") if n in pols]
    width = 0.8 / len(names)
    groups = (("all states", "optimal_action_mass_all", "states_all"),
              ("visited states", "optimal_action_mass_visited", "states_visited"))
    for i, (_, key, count) in enumerate(groups):
        for j, n in enumerate(names):
            mean = pols[n][key] / max(1, pols[n][count])
            ax.bar(i + (j - (len(names) - 1) / 2) * width, mean, width, label=n if i == 0 else None, color=f"C{j}")
            ax.text(i + (j - (len(names) - 1) / 2) * width, mean, f"{pols[n][key]:.0f}/{pols[n][count]}",
                    ha="center", va="bottom", fontsize=7)
    ax.axhline(0.2, color="0.5", ls="--", label="chance (1/5)")
    ax.set_xticks(range(2), [g[0] for g in groups])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("mean pi(optimal action | s)  (label: soft count / states)")
    ax.set_title("(a) agreement with the optimal policy")
    ax.legend(fontsize=8)
    ax = axes[1]
    order = [n for n in ("supervised", "sail", "optimal") if n in pols]
    means = [pols[n]["return_mean"] for n in order]
    errs = [2 * pols[n]["return_std"] for n in order]
    ax.bar(order, means, yerr=errs, capsize=6, color=[f"C{i}" for i in range(len(order))])
    ax.set_ylabel(f"return (+- 2 sigma), {pols[order[0]]['episodes']} episodes")
    ax.set_title("(b) return")
    if history:
        ax = axes[2]
        its = [h["iteration"] for h in history]
        ax.plot(its, [h["return_exact"] for h in history], label="SAIL (exact expected return)")
        ax.axhline(pols["optimal"]["return_exact"], color="k", ls="--", label="optimal")
        ax.axhline(pols["supervised"]["return_exact"], color="C0", ls=":", label="supervised")
        ax.set_xlabel("iteration")
        ax.set_title("(c) learning curve")
        ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def plot_fig3(results: dict, path: str) -> None:
    """Fig. 3b: failure rate against SAIL iterations, SAIL against the BC baseline."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    pols = results.get("policies") or {}
    bc = pols.get("bc")
    if bc is not None:
        ax.axhline(bc["failure_rate"], color="C1", ls="--",
                   label=f"supervised (BC): {bc['failure_rate']:.3f} over {bc['episodes']}")
        if "success_rate" in bc:
            ax.axhline(1 - bc["success_rate"], color="C1", ls=":",
                       label=f"BC, not reaching the end: {1 - bc['success_rate']:.3f}")
    history = [h for h in results.get("history") or [] if "failure_rate" in h]
    if history:
        its = [h["iteration"] for h in history]
        ax.plot(its, [h["failure_rate"] for h in history], "o-", color="C0", ms=3,
                label=f"SAIL during training ({history[-1].get('episodes_evaluated', '?')} traversals a point)")
        if all("success_rate" in h for h in history):
            ax.plot(its, [1 - h["success_rate"] for h in history], "o:", color="C0", ms=3, alpha=0.7,
                    label="SAIL during training, not reaching the end")
    sail = pols.get("sail")
    if sail is not None:
        x = history[-1]["iteration"] if history else 0
        ax.plot([x], [sail["failure_rate"]], "*", color="C0", ms=12,
                label=f"SAIL final: {sail['failure_rate']:.3f} over {sail['episodes']}")
        if "success_rate" in sail:
            ax.plot([x], [1 - sail["success_rate"]], "*", color="C0", ms=12, mfc="none",
                    label=f"SAIL final, not reaching the end: {1 - sail['success_rate']:.3f}")
    episodes = (results.get("timings") or {}).get("episodes")
    its = (results.get("timings") or {}).get("iterations")
    ax.set_xlabel("SAIL iterations" + (f" ({episodes} episodes in {its})" if episodes and its else ""))
    ax.set_ylabel("fraction of noisy traversals")
    ax.set_ylim(bottom=0)
    ax.set_title("Noisy BipedalWalker: falls (solid/dashed), no traversal (dotted)", fontsize=9)
    ax.legend(fontsize=7)
    _save(fig, path)
    plt.close(fig)
