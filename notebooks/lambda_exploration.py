# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Exploring λ_sim and λ_fov
#
# The legible planner minimises $C_{LA} = C_{Task} + \lambda_{sim} C_{Sim} + \lambda_{fov} C_{FOV}$ (Eq. 8).
# The paper leaves the balance between the two λ open; this notebook lets you look at it:
#
# 1. **Interactive**: sliders for λ_sim, λ_fov, the target observer's head heading and field of view, and the
#    scenario. The weights and the scene are dynamic inputs of the jitted planner, so nothing recompiles.
# 2. **Sweep**: a vmapped sweep of closed-loop runs over a `GRID × GRID` λ grid, with heatmaps of the simulated
#    observer's legibility score L (Eq. 11) and of the detour overhead over the closed-loop baseline (λ = 0), and
#    the gradient of L_soft − μ·overhead through the rollout drawn over them.
# 3. **Pareto front** between legibility and overhead.
# 4. **Fig. 6**: the observer's head turning 110° → 90° → 70°, and the path following it.
# 5. **Zig-zag**: where a large λ_sim starts to make the path reverse its heading.
#
# The sweep scores what the user gets: each grid point is a whole closed-loop run (the JAX rollout of
# `legibot simulate`: replanning at 5 Hz, the controller at 20 Hz, until arrival). `OPEN_LOOP = True` scores one
# receding-horizon plan (w waypoints, Δt apart) from the start instead, as if it were executed: much faster, but
# the score of an 8 s fragment. Sections 1, 4 and 5 look at single plans.
#
# Keep this file and `lambda_exploration.ipynb` in step with `jupytext --sync notebooks/lambda_exploration.py`.

# %% tags=["parameters"]
# Parameters (the CI test overrides these with a small grid and a short horizon).
GRID = 32                       # λ grid points per axis
SCENARIO = "restaurant-s1-target0"
LAMBDA_SIM_MAX = 80.0           # sweep range of λ_sim (default 40)
LAMBDA_FOV_MAX = 4.0            # sweep range of λ_fov (default 1)
HORIZON = None                  # None: the scenario's w (20)
ITERS = None                    # None: the scenario's task/legible iterations (80)
BATCH = 64                      # plans (or closed-loop runs) per compiled batch
OPEN_LOOP = False               # True: score one open-loop plan per grid point (fast) instead of a closed-loop run
GRAD_GRID = 4                   # gradient arrows per axis over the heatmap (0: none)
MU = 0.5                        # weight of the detour overhead in the gradient objective L_soft − μ·overhead
ZIGZAG_SCENARIO = "toy-two-goals"  # its goals are close in angle, so C_Sim pushes hard
ZIGZAG_POINTS = 41              # λ_sim values on the zig-zag line
ZIGZAG_MAX = 400.0              # largest λ_sim on the zig-zag line
CLOSED_LOOP = True              # run the closed-loop Fig. 6 variant (a few seconds)
CLOSED_LOOP_MAX_TIME = 40.0     # simulated seconds before the closed-loop run gives up

# %%
import dataclasses
import math
import time

import matplotlib.pyplot as plt
import numpy as np

import legibot_jax as lj
from legibot_jax.cli import enable_compilation_cache
from legibot_jax.plotting import draw_paths, draw_scene, frame_limits
from legibot_jax.registry import WEIGHTS, legibility_weight_names
from legibot_jax.sweep import common_config, pareto_front, score_path, sweep

# %matplotlib inline
enable_compilation_cache()  # a second run of the notebook skips the compile

ALL = {n: lj.load_scenario(n) for n in lj.builtin_scenarios()}


def _shares_config(a, b):
    try:
        common_config([a, b])
        return True
    except lj.InputError:  # e.g. distance grids of different shapes
        return False


# one config for every scenario offered: switching scenario never recompiles
SCENARIOS = {n: s for n, s in ALL.items() if _shares_config(ALL[SCENARIO], s)}
NAMES = list(SCENARIOS)
CONFIG = common_config(list(SCENARIOS.values()))
if HORIZON is not None:
    CONFIG = CONFIG.replace(horizon=int(HORIZON))
if ITERS is not None:
    CONFIG = CONFIG.replace(task_iters=int(ITERS), legible_iters=int(ITERS))
PLANNER = lj.LegibilityPlanner(CONFIG)
scn0 = SCENARIOS[SCENARIO]
print(f"planner config: w = {CONFIG.horizon}, Δt = {CONFIG.dt} s, "
      f"iterations {CONFIG.task_iters}/{CONFIG.legible_iters}")


# %% [markdown]
# ## 1. Interactive planning
#
# `with_view` changes O*'s head heading and field of view; `plan_pair` plans the legible path and the
# baseline. The first call compiles (seconds); the timing below is a warm call.

# %%
def with_view(scn, heading_deg=None, fov_deg=None):
    """The scenario with the target observer's heading and/or FOV replaced (degrees)."""
    k = scn.target_observer_index
    obs = list(scn.observers)
    o = obs[k]
    obs[k] = dataclasses.replace(
        o, heading=o.heading if heading_deg is None else math.radians(heading_deg),
        fov=o.fov if fov_deg is None else math.radians(fov_deg), heading_schedule=np.zeros((0, 2)))
    return dataclasses.replace(scn, observers=tuple(obs))


def plan_pair(scn, lambda_sim, lambda_fov):
    w = scn.weights._replace(lambda_sim=np.float32(lambda_sim), lambda_fov=np.float32(lambda_fov))
    scene = scn.build_scene(CONFIG)
    leg = PLANNER.plan(scene, w)
    base = PLANNER.plan(scene, w, baseline=True)
    return lj.plan_to_numpy(leg), lj.plan_to_numpy(base)


PLANNER.warmup(scn0.build_scene(CONFIG), scn0.weights)
t0 = time.perf_counter()
leg, base = plan_pair(scn0, 1.0, 0.5)
print(f"warm replan (legible + baseline): {1e3 * (time.perf_counter() - t0):.1f} ms")


# %%
def draw(scn, leg, base, ax=None, title=""):
    ax = ax or plt.subplots(figsize=(5.5, 6))[1]
    draw_scene(ax, scn)
    draw_paths(ax, scn, legible=leg.path, baseline=base.path, expected=leg.expected_paths)
    ax.plot(*scn.robot.xy, "s", color="k", ms=8)
    frame_limits(ax, scn, [leg.path, base.path])
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title(title, fontsize=9)
    return ax


# %% [markdown]
# The slider view keeps one figure. A λ change replans only the legible path (the baseline does not depend
# on λ) and moves the existing lines; a change of scenario, heading or FOV redraws the scene. The figure is
# rendered once per change, without the second, "tight" layout pass of the inline backend.

# %%
# %config InlineBackend.print_figure_kwargs = {"bbox_inches": None}


class Explorer:
    """Replan and redraw on every slider change; times both."""

    def __init__(self):
        self.fig, self.ax = plt.subplots(figsize=(5.5, 6))
        plt.close(self.fig)  # displayed explicitly, not by the inline backend
        self.view = None
        self.times = []

    def update(self, scenario, heading_deg, fov_deg, **lambdas):
        """Replan with one value per legibility weight (``lambdas``: name → value) and redraw."""
        t0 = time.perf_counter()
        scn = with_view(SCENARIOS[scenario], heading_deg, fov_deg)
        scene = scn.build_scene(CONFIG)
        w = scn.weights._replace(**{k: np.float32(v) for k, v in lambdas.items()})
        leg = lj.plan_to_numpy(PLANNER.plan(scene, w))
        t_plan = time.perf_counter() - t0
        view = (scenario, heading_deg, fov_deg)
        if view != self.view:  # a new scene: draw it, with the baseline
            base = lj.plan_to_numpy(PLANNER.plan(scene, w, baseline=True))
            ax = self.ax
            ax.clear()
            draw_scene(ax, scn)
            draw_paths(ax, scn, baseline=base.path)
            ax.plot(*scn.robot.xy, "s", color="k", ms=8)
            self.expected = [ax.plot(*leg.expected_paths[i].T, "--", lw=1.2, color="tab:green" if g.target else
                                     "tab:red")[0] for i, g in enumerate(scn.goals)]
            self.legible, = ax.plot(*leg.path.T, "-o", lw=2.2, ms=3, color="tab:blue", label="legible")
            frame_limits(ax, scn, [base.path])
            ax.legend(loc="upper right", fontsize=7)
            self.view = view
        else:  # only λ changed: move the lines
            self.legible.set_data(*leg.path.T)
            for line, p in zip(self.expected, leg.expected_paths):
                line.set_data(*p.T)
        sc = score_path(scn, leg.path, CONFIG.dt)
        lams = " ".join(f"{k.replace('lambda_', 'λ_')}={v:.2f}" for k, v in lambdas.items())
        self.ax.set_title(f"{scenario}  {lams}: L={sc['legibility']:.2f} "
                          f"(soft {sc['legibility_soft']:.3f})", fontsize=9)
        display(self.fig)  # noqa: F821 (IPython's display renders the PNG here)
        total = time.perf_counter() - t0
        self.times.append((t_plan, total))
        print(f"replan {1e3 * t_plan:.0f} ms, replan + redraw {1e3 * total:.0f} ms")


explorer = Explorer()
o_star = scn0.observers[scn0.target_observer_index]
LAMBDAS = legibility_weight_names()  # one slider per registered legibility term's λ, ranges from its registration
init = dict(scenario=SCENARIO, **{k: WEIGHTS[k].default for k in LAMBDAS},
            heading_deg=float(round(math.degrees(o_star.heading))), fov_deg=float(round(math.degrees(o_star.fov))))
try:
    import ipywidgets as widgets

    controls = dict(
        scenario=widgets.Dropdown(options=NAMES, value=init["scenario"], description="scenario"),
        **{k: widgets.FloatSlider(value=init[k], min=WEIGHTS[k].slider[0], max=WEIGHTS[k].slider[1],
                                  step=WEIGHTS[k].slider[2], description=k.replace("lambda_", "λ_")) for k in LAMBDAS},
        heading_deg=widgets.FloatSlider(value=init["heading_deg"], min=-180, max=180, step=5,
                                        description="O* heading°"),
        fov_deg=widgets.FloatSlider(value=init["fov_deg"], min=10, max=360, step=5, description="O* FOV°"),
    )
    out = widgets.interactive_output(explorer.update, controls)
    display(widgets.HBox([widgets.VBox(list(controls.values())), out]))  # noqa: F821
except ImportError:  # no ipywidgets: draw the default view once
    explorer.update(**init)

# %% [markdown]
# What a slider drag costs, once compiled (the first update above also drew the scene):

# %%
from IPython.utils.capture import capture_output

with capture_output():  # the timing runs render figures too; keep them out of the notebook
    for lam in np.linspace(0.0, 3.0, 6):
        explorer.update(**{**init, "lambda_sim": float(lam)})
t_plan, t_total = np.median(np.array(explorer.times[-6:]), axis=0)
print(f"λ change: median replan {1e3 * t_plan:.0f} ms, replan + redraw {1e3 * t_total:.0f} ms")

# %% [markdown]
# ## 2. A vmapped sweep over the λ grid
#
# `sweep` stacks every (λ_sim, λ_fov) into batches of `BATCH` and vmaps the jitted closed-loop rollout over them
# (sharded over devices when there are several). Each executed run is then scored on the host with the
# project's evaluator: L (hard: the observer's arg-max is G* with a 0.1 margin; soft: P(G*)), the detour
# overhead (length per metre of progress toward G*, relative to the closed-loop baseline's), heading reversals
# and collisions.

# %%
res = sweep([scn0], np.linspace(0.0, LAMBDA_SIM_MAX, GRID), np.linspace(0.0, LAMBDA_FOV_MAX, GRID),
            config=CONFIG, batch_size=BATCH, progress=True, open_loop=OPEN_LOOP)
t = res.timing
what = "closed-loop runs" if res.closed_loop else "plans"
r = t["rollouts_per_s"] if res.closed_loop else t["plans_per_s"]
rate = "n/a (one batch)" if r is None else f"{r:.2f} {what}/s"
print(f"{t['plans']} {what} in {t['batches']} batches of {t['batch_size']}: {rate} on {t['platform']} "
      f"(first batch, with the compile: {t['first_batch_s']:.1f} s)")
if res.closed_loop:
    print(f"arrived: {int(res.arrived.sum())}/{res.arrived.size}, runs with a collision: "
          f"{int((res.collisions > 0).sum())}, max heading reversals: {int(res.reversals.max())}")

# %%
# The gradient field: dJ/dλ of J = L_soft − μ·overhead through the closed-loop rollout (forward mode), on a
# coarse GRAD_GRID × GRAD_GRID lattice; arrows are scaled by the axis ranges so that they point uphill on the plot.
grad_pts = []
if GRAD_GRID and res.closed_loop:
    from legibot_jax.rollout import RolloutConfig, default_steps, objective_grad_fn, rollout_scene, stack

    rcfg = RolloutConfig(CONFIG)
    gfn = objective_grad_fn(rcfg, default_steps([scn0], rcfg), MU)
    g_scenes, g_weights = stack([rollout_scene(scn0, rcfg)]), stack([scn0.weights])
    b = res.baseline[0]
    base_detour = np.array([b["length"] / max(b["progress"], 1e-3)], np.float32)
    t0 = time.perf_counter()
    for a in np.linspace(0.0, LAMBDA_SIM_MAX, GRAD_GRID + 2)[1:-1]:
        for c in np.linspace(0.0, LAMBDA_FOV_MAX, GRAD_GRID + 2)[1:-1]:
            J, g, _ = gfn(np.array([a, c], np.float32), g_scenes, g_weights, base_detour)
            grad_pts.append((a, c, float(J), *np.asarray(g, float)))
    print(f"gradient field: {len(grad_pts)} points in {time.perf_counter() - t0:.1f} s (with the compile)")
grad_pts = np.array(grad_pts).reshape(-1, 5)

ext = [0.0, LAMBDA_FOV_MAX, 0.0, LAMBDA_SIM_MAX]
fig, axes = plt.subplots(1, 3, figsize=(15, 4))
for ax, data, title, cmap in ((axes[0], res.legibility[0], "L (hard)", "viridis"),
                              (axes[1], res.legibility_soft[0], "L (soft, P(G*))", "viridis"),
                              (axes[2], 100 * res.overhead[0], "detour overhead [%]", "magma")):
    im = ax.imshow(data, origin="lower", aspect="auto", extent=ext, cmap=cmap, interpolation="nearest")
    ax.set_xlabel("λ_fov")
    ax.set_ylabel("λ_sim")
    ax.set_title(f"{SCENARIO}: {title}", fontsize=9)
    fig.colorbar(im, ax=ax)
    if len(grad_pts):
        u, v = grad_pts[:, 4] * LAMBDA_FOV_MAX, grad_pts[:, 3] * LAMBDA_SIM_MAX  # range-scaled
        n = np.maximum(np.hypot(u, v), 1e-12)
        ax.quiver(grad_pts[:, 1], grad_pts[:, 0], u / n, v / n, color="w", angles="uv", scale=12, width=0.006)
fig.tight_layout()
plt.show()
for a, c, J, ga, gc in grad_pts:
    print(f"  λ_sim {a:6.2f} λ_fov {c:5.2f}: J = {J:+.3f}, dJ/dλ_sim = {ga:+.4f}, dJ/dλ_fov = {gc:+.4f}")
print(f"baseline: L = {res.baseline[0]['legibility']:.2f} (soft {res.baseline[0]['legibility_soft']:.3f}), "
      f"length {res.baseline[0]['length']:.2f} m")

# %% [markdown]
# ## 3. The Pareto front
#
# A grid point is on the front when no other point is both at least as legible (soft L, which separates
# points that the hard score ties) and at most as long a detour.

# %%
L, oh = res.legibility_soft[0], res.overhead[0]
front = pareto_front(L, oh)
ii, jj = np.unravel_index(front, L.shape)
fig, ax = plt.subplots(figsize=(6, 4))
ax.scatter(100 * oh.ravel(), L.ravel(), s=8, alpha=0.35, label="grid points")
ax.plot(100 * oh.ravel()[front], L.ravel()[front], "r-o", ms=4, label="Pareto front")
for k, (i, j) in enumerate(zip(ii, jj)):
    if k % max(1, len(front) // 6) == 0:
        ax.annotate(f"({res.lambda_sim[i]:.2g}, {res.lambda_fov[j]:.2g})", (100 * oh[i, j], L[i, j]),
                    textcoords="offset points", xytext=(4, -10), fontsize=7)
ax.set_xlabel("detour overhead over the baseline [%]")
ax.set_ylabel("legibility L (soft)")
ax.grid(alpha=0.3)
ax.legend(loc="lower right", fontsize=8)
plt.show()
print(f"front (λ_sim, λ_fov, L soft, overhead %), {len(front)} points, every "
      f"{max(1, len(front) // 12)}th shown:")
for i, j in list(zip(ii, jj))[:: max(1, len(front) // 12)]:
    print(f"  {res.lambda_sim[i]:6.3f} {res.lambda_fov[j]:6.3f}  {L[i, j]:.3f}  {100 * oh[i, j]:+6.2f}")

# %% [markdown]
# ## 4. Fig. 6: the head turns, the path follows
#
# O* turns its head from 110° to 90° to 70°. With C_FOV the planner keeps the robot where O* looks, so the
# plan bends with the gaze; the baseline does not change. A narrower field of view (60°) makes the effect
# plain.

# %%
HEADINGS = (110, 90, 70)
fig, axes = plt.subplots(1, len(HEADINGS), figsize=(10, 6))
fig6_paths = {}
for ax, h in zip(axes, HEADINGS):
    scn = with_view(scn0, h, 60)
    leg, base = plan_pair(scn, *(float(v) for v in (scn0.weights.lambda_sim, scn0.weights.lambda_fov)))
    fig6_paths[h] = leg.path
    draw(scn, leg, base, ax=ax, title=f"O* heading {h}°: C_FOV = {leg.costs['fov']:.2f}")
fig.tight_layout()
plt.show()
print("mean lateral shift of the legible plan from 110° to 70°: "
      f"{np.mean(fig6_paths[70][:, 0] - fig6_paths[110][:, 0]):+.2f} m (x)")

# %% [markdown]
# The same in closed loop: the head follows the schedule 110° (t = 0) → 90° (t = 5 s) → 70° (t = 10 s) while
# the robot replans at 5 Hz.

# %%
if CLOSED_LOOP:
    from legibot_jax.sim.loop import simulate

    k = scn0.target_observer_index
    sched = np.array([[0.0, math.radians(110)], [5.0, math.radians(90)], [10.0, math.radians(70)]])
    obs = list(scn0.observers)
    obs[k] = dataclasses.replace(obs[k], heading=math.radians(110), fov=math.radians(60), heading_schedule=sched)
    turning = dataclasses.replace(scn0, observers=tuple(obs))
    runs = {p: simulate(turning, planner=p, planner_obj=PLANNER, max_time=CLOSED_LOOP_MAX_TIME)
            for p in ("legible", "baseline")}
    fig, ax = plt.subplots(figsize=(5.5, 6))
    draw_scene(ax, turning, t=10.0)
    for p, r in runs.items():
        ax.plot(r.trajectory[:, 1], r.trajectory[:, 2], "-", lw=2.2 if p == "legible" else 1.5,
                label=f"{p}: {r.stop_reason}, {r.path_length:.1f} m")
    frame_limits(ax, turning, [r.trajectory[:, 1:3] for r in runs.values()])
    ax.legend(loc="lower left", fontsize=7)
    ax.set_title("closed loop, head 110° → 90° → 70°", fontsize=9)
    plt.show()

# %% [markdown]
# ## 5. Zig-zag: where a large λ_sim makes the path reverse
#
# C_Sim pushes the path away from the other goals' expected paths. Pushed hard, the optimiser trades
# smoothness for dissimilarity and the direction of travel starts to swing left and right. A *heading
# reversal* is a change of turning sense by at least 10° (`legibot_jax.evaluation.heading_reversals`):
# a straight line or a single arc has 0, an S-bend (or a hook at the end of the horizon) 1, a zig-zag 2 or more.

# %%
zscn = ALL[ZIGZAG_SCENARIO]
zcfg = CONFIG if ZIGZAG_SCENARIO in SCENARIOS else zscn.config.replace(
    horizon=CONFIG.horizon, task_iters=CONFIG.task_iters, legible_iters=CONFIG.legible_iters)
zz = sweep([zscn], np.linspace(0.0, ZIGZAG_MAX, ZIGZAG_POINTS), [float(zscn.weights.lambda_fov)],
           config=zcfg, batch_size=BATCH, progress=True, open_loop=True)  # the shape of one plan
rev = zz.reversals[0, :, 0]
lam = zz.lambda_sim
fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(13, 5), gridspec_kw={"width_ratios": [1, 1.3]})
ax0.step(lam, rev, where="mid")
ax0.set_xlabel("λ_sim")
ax0.set_ylabel("heading reversals of the plan")
ax0.grid(alpha=0.3)
ax0b = ax0.twinx()
ax0b.plot(lam, 100 * zz.overhead[0, :, 0], ":", color="0.4")
ax0b.set_ylabel("detour overhead [%] (dotted)")
ax0.set_title(f"{ZIGZAG_SCENARIO}, λ_fov = {float(zscn.weights.lambda_fov):g}", fontsize=9)
draw_scene(ax1, zscn)
picks = np.unique(np.linspace(0, len(lam) - 1, 5).astype(int))
for i in picks:
    p = zz.paths[0, i, 0]
    ax1.plot(p[:, 0], p[:, 1], "-o", ms=2, lw=1.5, label=f"λ_sim = {lam[i]:.1f}: {rev[i]} reversals")
frame_limits(ax1, zscn, [zz.paths[0, i, 0] for i in picks])
ax1.legend(loc="upper left", fontsize=7)
plt.show()
for n in (1, 2):
    hit = np.flatnonzero(rev >= n)
    print(f"first λ_sim with ≥ {n} heading reversal(s):", "none in range" if not len(hit) else f"{lam[hit[0]]:.2f}")
