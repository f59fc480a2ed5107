"""The figure of a sweep: heatmaps of L and of the detour overhead per scenario, and the Pareto front."""

from __future__ import annotations

from matplotlib.figure import Figure  # no pyplot: the caller's backend is left alone

from legibot_jax.outputs import atomic_path
from legibot_jax.sweep.ranges import axis_label
from legibot_jax.sweep.result import SweepResult
from legibot_jax.sweep.scoring import pareto_front


def plot_sweep(result: SweepResult, path_out, *, mode: str = "hard") -> None:
    """Heatmaps ``(N0, N1)`` of L and of the detour overhead per scenario, and the Pareto front (written atomically).

    The rows of each heatmap are the first axis (``result.axes[0]``), its columns the second; the labels
    carry the weights' registered units.
    """
    S = len(result.scenarios)
    fig = Figure(figsize=(13, 3.6 * S))
    axes = fig.subplots(S, 3, squeeze=False)
    v0, v1 = result.values
    ext = [v1.min(), v1.max(), v0.min(), v0.max()]
    L = result.score(mode)
    for k, scn in enumerate(result.scenarios):
        for ax, data, title, cmap, lim in ((axes[k, 0], L[k], f"legibility L ({mode})", "viridis", (0, 1)),
                                           (axes[k, 1], 100 * result.overhead[k], "detour overhead [%]", "magma",
                                            (None, None))):
            im = ax.imshow(data, origin="lower", aspect="auto", extent=ext, cmap=cmap, interpolation="nearest",
                           vmin=lim[0], vmax=lim[1])
            ax.set_xlabel(axis_label(result.axes[1]))
            ax.set_ylabel(axis_label(result.axes[0]))
            ax.set_title(f"{scn.name}: {title}", fontsize=9)
            fig.colorbar(im, ax=ax)
        ax = axes[k, 2]
        ax.scatter(100 * result.overhead[k].ravel(), result.legibility_soft[k].ravel(), s=6, alpha=0.4,
                   label="grid points")
        front = pareto_front(result.legibility_soft[k], result.overhead[k])
        ax.plot(100 * result.overhead[k].ravel()[front], result.legibility_soft[k].ravel()[front], "r-o", ms=3,
                label="Pareto front")
        ax.set_xlabel("detour overhead [%]")
        ax.set_ylabel("legibility L (soft)")
        ax.set_title(f"{scn.name}: Pareto front", fontsize=9)
        ax.legend(loc="lower right", fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(path_out) as tmp:
        fig.savefig(tmp, dpi=100)
