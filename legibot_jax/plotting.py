"""Figures in the style of the paper's Fig. 1: scene, FOV cones, expected paths, legible and baseline paths.

Uses matplotlib's object API (a ``Figure`` on its own Agg canvas, never pyplot), so importing it leaves the
caller's backend alone (inline plots in Jupyter keep working); nothing here is imported by the core.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Wedge

from legibot_jax.outputs import atomic_path

TARGET_COLOUR = "tab:green"
OTHER_COLOUR = "tab:red"
LEGIBLE_COLOUR = "tab:blue"
BASELINE_COLOUR = "0.35"


def draw_scene(ax, scenario, *, t: float = 0.0, fov_radius: float = 2.5, observers=None) -> None:
    """Draw walls, round obstacles, goals, observers with FOV cones and moving people at time ``t``."""
    for x1, y1, x2, y2 in scenario.segments:
        ax.plot([x1, x2], [y1, y2], color="k", lw=2, solid_capstyle="round")
    for x, y, r in scenario.circles:
        ax.add_patch(Circle((x, y), r, facecolor="0.8", edgecolor="0.4"))
    pxy, _, prad = scenario.people_at(t)
    for (x, y), r in zip(pxy, prad):
        ax.add_patch(Circle((x, y), r, facecolor="tab:orange", edgecolor="k", alpha=0.8))
    for i, g in enumerate(scenario.goals):
        c = TARGET_COLOUR if g.target else OTHER_COLOUR
        ax.plot(*g.xy, marker="*", ms=14, color=c, mec="k", zorder=5)
        ax.annotate(g.name, g.xy, textcoords="offset points", xytext=(6, 6), fontsize=8)
    obs = scenario.observers_at(t) if observers is None else observers
    tgt = scenario.target_observer_index
    for i, o in enumerate(obs):
        a0 = math.degrees(o.heading - o.fov / 2)
        a1 = math.degrees(o.heading + o.fov / 2)
        ax.add_patch(Wedge(o.xy, fov_radius, a0, a1, alpha=0.15 if i == tgt else 0.07,
                           color="tab:purple" if i == tgt else "0.5"))
        ax.plot(*o.xy, "o", color="tab:purple" if i == tgt else "0.4", ms=7, zorder=5)
        ax.arrow(o.xy[0], o.xy[1], 0.4 * math.cos(o.heading), 0.4 * math.sin(o.heading), width=0.03,
                 color="k", zorder=6)


def draw_paths(ax, scenario, *, legible=None, baseline=None, expected=None, executed=None) -> None:
    """Draw the expected paths (target green, others red), the legible and baseline plans, and a trajectory."""
    if expected is not None:
        for i, g in enumerate(scenario.goals):
            p = np.asarray(expected[i])
            ax.plot(p[:, 0], p[:, 1], "--", lw=1.3, color=TARGET_COLOUR if g.target else OTHER_COLOUR,
                    label=f"expected → {g.name}")
    if baseline is not None:
        b = np.asarray(baseline)
        ax.plot(b[:, 0], b[:, 1], "-", lw=2, color=BASELINE_COLOUR, label="baseline")
    if legible is not None:
        p = np.asarray(legible)
        ax.plot(p[:, 0], p[:, 1], "-o", lw=2.2, ms=3, color=LEGIBLE_COLOUR, label="legible")
    if executed is not None:
        e = np.asarray(executed)
        ax.plot(e[:, 0], e[:, 1], "-", lw=2.5, color=LEGIBLE_COLOUR, alpha=0.9, label="executed")


def frame_limits(ax, scenario, extra_points=()) -> None:
    pts = [scenario.robot.xy] + [g.xy for g in scenario.goals] + [o.xy for o in scenario.observers]
    pts += [np.asarray(p).reshape(-1, 2) for p in extra_points]
    pts = np.concatenate([np.asarray(p).reshape(-1, 2) for p in pts])
    lo, hi = pts.min(0) - 1.5, pts.max(0) + 1.5
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def plot_plan(scenario, path_out, *, legible, baseline, expected, title: str | None = None) -> None:
    """Write a Fig. 1-style PNG of one planning step (``path_out`` is written atomically)."""
    fig = Figure(figsize=(6, 7))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    draw_scene(ax, scenario)
    draw_paths(ax, scenario, legible=legible, baseline=baseline, expected=expected)
    ax.plot(*scenario.robot.xy, "s", color="k", ms=9, label="robot")
    frame_limits(ax, scenario, [legible, baseline])
    ax.legend(loc="best", fontsize=7)
    ax.set_title(title or scenario.name)
    fig.tight_layout()
    with atomic_path(path_out) as tmp:
        fig.savefig(tmp, dpi=110)
