"""Animated GIFs and static plots of closed-loop runs (matplotlib + Pillow)."""

from __future__ import annotations

import math

import numpy as np
from PIL import Image
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Wedge

from legibot_jax.outputs import atomic_path
from legibot_jax.plotting import (BASELINE_COLOUR, LEGIBLE_COLOUR, OTHER_COLOUR, TARGET_COLOUR,
                                  draw_scene, frame_limits)


def plot_runs(scenario, runs: dict, out_path, title: str | None = None) -> None:
    """Static PNG: the scene with each run's executed trajectory (legible blue, baseline grey)."""
    fig = Figure(figsize=(5.5, 7))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    draw_scene(ax, scenario)
    for name, run in runs.items():
        tr = run.trajectory
        ax.plot(tr[:, 1], tr[:, 2], lw=2.5, color=LEGIBLE_COLOUR if name == "legible" else BASELINE_COLOUR,
                label=f"{name} ({run.sim_time:.1f} s, {run.path_length:.2f} m)")
    ax.plot(*scenario.robot.xy, "s", color="k", ms=8)
    frame_limits(ax, scenario, [r.trajectory[:, 1:3] for r in runs.values()])
    ax.legend(fontsize=7, loc="best")
    ax.set_title(title or scenario.name)
    fig.tight_layout()
    with atomic_path(out_path) as tmp:
        fig.savefig(tmp, dpi=100)


def animate_run(run, out_path, *, fps: float = 5.0, sim_rate: float = 2.0, dpi: int = 60,
                fov_radius: float = 4.0) -> int:
    """Write a GIF of a run: scene, FOV cones (turning heads), expected paths, the plan and the executed path.

    Args:
        run: A :class:`~legibot_jax.stack.loop.RunResult`.
        out_path: ``.gif`` path (written atomically).
        fps: GIF frames per second.
        sim_rate: Frames per simulated second.
        dpi: Resolution.
        fov_radius: Drawn length of the FOV cones, m.

    Returns:
        The number of frames.
    """
    scn = run.scenario
    tr = run.trajectory
    plans = [r for r in run.replans if "path" in r]
    times = np.arange(0.0, tr[-1, 0] + 1e-9, 1.0 / sim_rate)
    fig = Figure(figsize=(4.6, 5.6), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.subplots()
    for x1, y1, x2, y2 in scn.segments:
        ax.plot([x1, x2], [y1, y2], color="k", lw=2)
    for x, y, r in scn.circles:
        ax.add_patch(Circle((x, y), r, facecolor="0.8", edgecolor="0.4"))
    for g in scn.goals:
        ax.plot(*g.xy, "*", ms=12, mec="k", color=TARGET_COLOUR if g.target else OTHER_COLOUR, zorder=5)
    frame_limits(ax, scn, [tr[:, 1:3]])
    tgt = scn.target_observer_index
    wedges = []
    for i, o in enumerate(scn.observers):
        w = Wedge(o.xy, fov_radius, 0, 1, alpha=0.15 if i == tgt else 0.06, color="tab:purple" if i == tgt else "0.5")
        ax.add_patch(w)
        ax.plot(*o.xy, "o", ms=6, color="tab:purple" if i == tgt else "0.4", zorder=5)
        wedges.append(w)
    people = [ax.add_patch(Circle((0, 0), p.radius, color="tab:orange", ec="k", zorder=6)) for p in scn.people]
    exp_lines = [ax.plot([], [], "--", lw=1.2, color=TARGET_COLOUR if g.target else OTHER_COLOUR)[0]
                 for g in scn.goals]
    plan_line, = ax.plot([], [], "-", lw=1.5, color=LEGIBLE_COLOUR, alpha=0.6)
    done_line, = ax.plot([], [], "-", lw=2.5, color=LEGIBLE_COLOUR if run.planner == "legible" else BASELINE_COLOUR)
    robot = ax.add_patch(Circle(scn.robot.xy, scn.robot.radius, color="k", alpha=0.85, zorder=7))
    heading, = ax.plot([], [], "w-", lw=2, zorder=8)
    ax.set_title(f"{scn.name} · {run.planner}")  # static: drawn once, with the frame
    clock = fig.text(0.98, 0.995, "", ha="right", va="top", fontsize=9)  # above the axes: the only text per frame
    plan_t = np.array([p["t"] for p in plans]) if plans else np.zeros(0)

    def draw(t):
        for w, o in zip(wedges, scn.observers_at(t)):
            w.set_theta1(math.degrees(o.heading - o.fov / 2))
            w.set_theta2(math.degrees(o.heading + o.fov / 2))
        pxy, _, _ = scn.people_at(t)
        for c, xy in zip(people, pxy):
            c.center = tuple(xy)
        if len(plan_t):
            p = plans[int(np.clip(np.searchsorted(plan_t, t, side="right") - 1, 0, len(plans) - 1))]
            for i, line in enumerate(exp_lines):
                line.set_data(p["expected"][i][:, 0], p["expected"][i][:, 1])
                line.set_color(TARGET_COLOUR if i == p["target"] else OTHER_COLOUR)
            plan_line.set_data(p["path"][:, 0], p["path"][:, 1])
        k = int(np.clip(np.searchsorted(tr[:, 0], t), 0, len(tr) - 1))
        done_line.set_data(tr[: k + 1, 1], tr[: k + 1, 2])
        x, y, yaw = tr[k, 1:]
        robot.center = (x, y)
        heading.set_data([x, x + 0.3 * math.cos(yaw)], [y, y + 0.3 * math.sin(yaw)])
        clock.set_text(f"t = {t:4.1f} s")
        return []

    # Blitting: the figure without the axes' contents (frame, ticks, labels, the title: most of a full draw) is
    # rendered once; each frame restores it and draws the axes' artists in matplotlib's order (zorder, then
    # insertion), so a frame costs one draw of ~20 artists and a short clock text instead of matplotlib.animation's
    # two full figure draws.
    artists = sorted([*ax.patches, *ax.lines, *ax.texts], key=lambda a: a.get_zorder()) + [clock]
    for a in artists:
        a.set_animated(True)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    frames = []
    for t in list(times) + [times[-1]] * 3:  # hold the last frame
        draw(t)
        canvas.restore_region(background)
        for a in artists:
            fig.draw_artist(a)
        frames.append(Image.frombuffer("RGBA", canvas.get_width_height(), bytes(canvas.buffer_rgba()), "raw",
                                       "RGBA", 0, 1))
    with atomic_path(out_path) as tmp:
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0)
    return len(times) + 3
