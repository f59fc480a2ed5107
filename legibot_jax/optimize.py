r"""The two-step planner: predict every goal's expected path, then optimise the legible path.

1. :func:`predict_expected_paths` — ξ̃^G = argmin C_Task(ξ; G) for every goal slot, vmapped over goals.
2. :func:`optimize_legible` — ξ = argmin C_LA(ξ) (Eq. 8) from several starts, vmapped over starts.

Both optimise the waypoints ξ_1..ξ_w (ξ_0 is the robot, fixed) by gradient
descent with optax inside a ``lax.while_loop``; :func:`plan_step` chains them
under one ``jit``. Nothing here raises inside jit: failures come back as a
:class:`~legibot_jax.types.Status` code.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from legibot_jax import costs, registry, xla
from legibot_jax.geometry import safe_norm
from legibot_jax.types import Plan, PlannerConfig, Scene, Status, Weights


def straight_paths(scene: Scene, weights: Weights, config: PlannerConfig) -> jax.Array:
    """Straight lines from the robot toward every goal at the preferred speed, stopping at arrival.

    Returns:
        ``(G, w+1, 2)``.
    """
    t = jnp.arange(config.horizon + 1, dtype=jnp.float32) * config.dt
    d = scene.goals - scene.robot_xy  # (G, 2)
    dist = safe_norm(d)
    u = d / dist[:, None]
    reach = jnp.maximum(dist - scene.arrive_distance, 0.0)
    s = jnp.minimum(weights.preferred_speed * t[None], reach[:, None])  # (G, T+1)
    return scene.robot_xy + s[..., None] * u[:, None, :]


def shift_path(path: jax.Array, steps: jax.Array, start_xy: jax.Array) -> jax.Array:
    """Receding-horizon warm start: advance ``path`` by ``steps`` waypoints (fractional).

    Waypoints past the end are extrapolated with the last step's velocity, and
    the first waypoint is replaced by the robot's current position.

    Args:
        path: ``(w+1, 2)``.
        steps: ``()`` elapsed time / Δt.
        start_xy: ``(2,)``.
    """
    n = path.shape[0]
    idx = jnp.arange(n, dtype=path.dtype) + steps
    i0 = jnp.clip(jnp.floor(idx), 0, n - 2).astype(jnp.int32)
    f = idx - i0
    out = path[i0] * (1 - f)[:, None] + path[i0 + 1] * f[:, None]
    return out.at[0].set(start_xy)


def smoothing_preconditioner(n: int) -> jax.Array:
    r"""CHOMP-style covariant preconditioner :math:`A^{-1}` for ``n`` free waypoints.

    :math:`A = K^\top K + 0.05 I`, with K the first-difference operator whose first
    row is anchored at the (fixed) robot position. Multiplying the gradient by
    :math:`A^{-1}` (normalised to unit diagonal maximum) spreads each update
    smoothly along the path, so Adam's per-coordinate steps do not make the path zig-zag.

    Returns:
        ``(n, n)`` float32 constant.
    """
    import numpy as np

    k = np.eye(n) - np.eye(n, k=-1)
    a = k.T @ k + 0.05 * np.eye(n)
    ainv = np.linalg.inv(a)
    return jnp.asarray(ainv / ainv.max(), jnp.float32)


#: Bandwidth of C_LA's Hessian in waypoints: every term couples at most four consecutive waypoints (the jerk),
#: so waypoints more than 3 apart never interact. :func:`banded_hessian` relies on it (tested against the dense one).
HESSIAN_BANDWIDTH = 3


def banded_hessian(f, x: jax.Array, bandwidth: int = HESSIAN_BANDWIDTH) -> tuple[jax.Array, jax.Array, jax.Array]:
    r"""Value, gradient and exact Hessian of ``f`` at ``x`` from ``2(2b+1)`` Hessian-vector products.

    The waypoints are coloured ``t mod (2b+1)``: two waypoints of one colour are more than ``2b`` apart,
    so the rows they touch never overlap, and one product :math:`H v_c` with the seed
    :math:`v_c = \sum_{t \equiv c} e_{t,d}` carries every column of that colour (Curtis–Powell–Reid):

    .. math:: H_{(s,e),(t,d)} = [H v_{c(t),d}]_{(s,e)}\ \ \text{if}\ |s - t| \le b,\ \text{else}\ 0.

    For w = 20 that is 14 products instead of the 40 of a dense Hessian, whatever w.

    Args:
        f: Scalar function of ``(n, 2)`` waypoints.
        x: ``(n, 2)``.
        bandwidth: b, in waypoints.

    Returns:
        ``f(x)`` ``()``, gradient ``(n, 2)`` and Hessian ``(2n, 2n)`` (row index ``2t + d``), symmetrised.
    """
    n = x.shape[0]
    fx, g = jax.value_and_grad(f)(x)
    _, hvp = jax.linearize(jax.grad(f), x)
    hv = jax.vmap(hvp)(_colour_seeds(n, x.dtype, bandwidth))
    return fx, g, _assemble_band(hv, n, bandwidth)


#: Largest Newton step of one waypoint, m (a trust region in the ∞-norm).
NEWTON_MAX_STEP = 0.5
#: Finite-difference step of the Hessian columns, m.
FD_STEP = 1e-3


def _colour_seeds(n: int, dtype, bandwidth: int = HESSIAN_BANDWIDTH) -> jax.Array:
    """``(2k, n, 2)`` seeds of :func:`banded_hessian`: colour ``t mod k`` (k = 2b+1) times direction d."""
    k = min(2 * bandwidth + 1, n)
    colour = jnp.arange(n) % k
    eye2 = jnp.eye(2, dtype=dtype)
    seeds = (colour[None, :] == jnp.arange(k)[:, None]).astype(dtype)[:, None, :, None] * eye2[None, :, None, :]
    return seeds.reshape(2 * k, n, 2)


def _assemble_band(hv: jax.Array, n: int, bandwidth: int = HESSIAN_BANDWIDTH) -> jax.Array:
    """``(2k, n, 2)`` products with :func:`_colour_seeds` → symmetric ``(2n, 2n)`` banded Hessian."""
    k = min(2 * bandwidth + 1, n)
    t = jnp.arange(n)
    h4 = jnp.transpose(hv.reshape(k, 2, n, 2)[t % k], (2, 3, 0, 1))  # [s, e, t, d]
    band = (jnp.abs(t[:, None] - t[None, :]) <= bandwidth).astype(hv.dtype)
    h = (h4 * band[:, None, :, None]).reshape(2 * n, 2 * n)
    return 0.5 * (h + h.T)


def _fd_value_grad_hessian(f, x: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    r"""Value, gradient and banded Hessian of ``f`` at ``x`` from ``1 + 2(2b+1)`` gradients, one vmapped batch.

    Column block c of the Hessian is the gradient difference along the colour seed :math:`v_c` of
    :func:`banded_hessian`, :math:`H v_c \approx (\nabla f(x + \epsilon v_c) - \nabla f(x))/\epsilon`
    (ε = ``FD_STEP``; Curtis, Powell & Reid 1974). The loop body then holds one copy of the gradient
    graph, not a forward-over-reverse one: that keeps the compile close to Adam's.
    """
    n = x.shape[0]
    seeds = _colour_seeds(n, x.dtype)
    pts = jnp.concatenate([x[None], x[None] + FD_STEP * seeds], axis=0)
    vals, grads = jax.vmap(jax.value_and_grad(f))(pts)
    hv = (grads[1:] - grads[0][None]) / FD_STEP
    return vals[0], grads[0], _assemble_band(hv, n)


def abs_inverse(h: jax.Array, r: jax.Array, floor: float, damping=None, tiny: float = 0.0
                ) -> tuple[jax.Array, jax.Array]:
    r"""|H|⁻¹ r with the eigenvalues' magnitudes floored (and optionally damped): the Hessian modification of
    the saddle-free Newton step (:func:`_newton_direction`) and of the implicit plan tangent (:func:`solve_lanes`).

    .. math:: H = V \Lambda V^\top,\qquad |H|^{-1} r = V\,\operatorname{diag}\Big(\frac{1}{\max(|\lambda_i|,
              f \max_j |\lambda_j| + \epsilon) + \mu (\operatorname{mean}|\lambda| + 10^{-6})}\Big) V^\top r

    Args:
        h: ``(m, m)`` symmetric matrix.
        r: ``(m,)`` right-hand side.
        floor: f, relative to the largest |λ|.
        damping: μ (Levenberg–Marquardt, relative to the mean |λ|), or None for none.
        tiny: ε, an absolute floor.

    Returns:
        ``((m,) solution, () bool)``: whether the decomposition is finite (a function of ``h`` alone, so a
        caller may gate a tangent rule on it and stay linear in ``r``).
    """
    lam, v = jnp.linalg.eigh(h)
    a = jnp.abs(lam)
    d = jnp.maximum(a, floor * jnp.max(a) + tiny)  # + 0.0 changes no bit: both sides are ≥ 0
    if damping is not None:
        d = d + damping * (jnp.mean(a) + 1e-6)
    return v @ ((v.T @ r) / d), jnp.all(jnp.isfinite(v)) & jnp.all(jnp.isfinite(d))


def _newton_direction(g: jax.Array, h: jax.Array, mu: jax.Array) -> tuple[jax.Array, jax.Array]:
    r"""Saddle-free damped Newton step: the Hessian modification :math:`|H|` plus Levenberg–Marquardt damping.

    .. math:: H = V \Lambda V^\top,\qquad
              \delta = -V\,\operatorname{diag}\Big(\frac{1}{\max(|\lambda_i|, 10^{-4}\lambda_{max}) + \mu \bar\lambda}\Big) V^\top g,
              \qquad \bar\lambda = \operatorname{mean}|\lambda| + 10^{-6}

    C_LA is not convex (C_Sim's cosines and the visibility sigmoid make H strongly indefinite where
    the path bends), and a damping μI large enough to make H positive definite would turn the step
    into a tiny gradient step. Taking |λ| (Dauphin et al. 2014) moves along negative-curvature
    directions by |g_i|/|λ_i| instead, downhill. The step is scaled so that no waypoint moves more
    than ``NEWTON_MAX_STEP``.

    Args:
        g: ``(n, 2)`` gradient.
        h: ``(2n, 2n)`` symmetric Hessian.
        mu: ``()`` damping (relative).

    Returns:
        ``(δ (n, 2), μ)``; δ = 0 if the decomposition is not finite.
    """
    n = g.shape[0]
    dx = -abs_inverse(h, g.reshape(-1), 1e-4, mu)[0]
    big = jnp.max(jnp.abs(dx))
    dx = dx * jnp.minimum(1.0, NEWTON_MAX_STEP / jnp.maximum(big, 1e-12))
    ok = jnp.all(jnp.isfinite(dx))
    return jnp.where(ok, dx, 0.0).reshape(n, 2), mu


class NewtonState(NamedTuple):
    """Carry of the damped Newton loop: the best point so far with its value, gradient, Hessian, and the next step."""

    fx: jax.Array  #: ``()`` f at x (inf before the first evaluation)
    g: jax.Array  #: ``(n, 2)``
    h: jax.Array  #: ``(2n, 2n)``
    mu: jax.Array  #: ``()`` damping
    dx: jax.Array  #: ``(n, 2)`` the step to try next


def _newton_init(x: jax.Array) -> NewtonState:
    n = x.shape[0]
    return NewtonState(jnp.asarray(jnp.inf, x.dtype), jnp.zeros_like(x), jnp.eye(2 * n, dtype=x.dtype),
                       jnp.asarray(1e-2, x.dtype), jnp.zeros_like(x))


def _newton_update(f, x: jax.Array, s: NewtonState) -> tuple[jax.Array, NewtonState, jax.Array]:
    r"""One iteration of Levenberg–Marquardt-damped Newton with a gain-ratio test.

    .. math:: \rho = \frac{f(x) - f(x + \delta)}{-(g^\top\delta + \tfrac12 \delta^\top H \delta)}

    The trial point x + δ is evaluated with its value, gradient and finite-difference Hessian
    (:func:`_fd_value_grad_hessian`) in one batch, so an accepted step already carries what the next
    one needs. C_LA is not convex (hinges, the visibility sigmoid, C_Sim's cosines), so H may be
    indefinite: :func:`_newton_direction` takes |H| and the damping μ as a trust region. A step that does
    not decrease f (ρ < 10⁻⁴), or a non-finite one, is rejected and μ × 4; ρ > 0.75 gives μ / 3. The first iteration only
    evaluates the start (f = inf before it).

    Returns:
        ``(x, state, step)``: the accepted point, the new state (with the next step), and the
        largest waypoint move of that next step, m (the convergence measure).
    """
    trial = x + s.dx
    fn, gn, hn = _fd_value_grad_hessian(f, trial)
    dxv = s.dx.reshape(-1)
    pred = -(s.g.reshape(-1) @ dxv + 0.5 * dxv @ (s.h @ dxv))
    rho = (s.fx - fn) / jnp.maximum(pred, 1e-12)
    finite = jnp.isfinite(fn) & jnp.all(jnp.isfinite(gn)) & jnp.all(jnp.isfinite(hn))
    first = ~jnp.isfinite(s.fx)
    ok = finite & (first | ((fn <= s.fx) & (rho > 1e-4)))
    mu = jnp.where(ok, jnp.where(first | (rho > 0.75), s.mu / 3.0, s.mu), s.mu * 4.0)
    x = jnp.where(ok, trial, x)
    fx = jnp.where(ok, fn, s.fx)
    g = jnp.where(ok, gn, s.g)
    h = jnp.where(ok, hn, s.h)
    dx, mu = _newton_direction(g, h, mu)
    step = jnp.where(jnp.isfinite(fx), jnp.max(jnp.abs(dx)), 1e9)
    return x, NewtonState(fx, g, h, jnp.clip(mu, 1e-6, 1e6), dx), step


def _minimise(f, x0: jax.Array, config: PlannerConfig, iters, learning_rate=None):
    """Minimise ``f(x)`` from ``x0`` with the configured optimiser.

    ``config.optimizer``:

    * ``"newton"`` — damped Newton on the banded Hessian (:func:`_newton_update`); converged when
      a proposed step moves no waypoint more than ``config.tol``;
    * ``"adam"`` — optax Adam on the CHOMP-preconditioned gradient, step size decaying
      geometrically from ``learning_rate`` (default ``config.learning_rate``) to 5 % of it over ``iters``;
    * ``"lbfgs"`` — optax L-BFGS with its zoom line search.

    ``config.loop``:

    * ``"fixed"`` (default) — exactly ``iters`` iterations, a traced count (warm and cold steps share
      one program). The trip count is the same for every vmapped lane, so the loop's predicate is not
      batched: no lane waits on another's convergence test and no carry is masked. This is what makes
      a warm replan cost its iterations and nothing else (README, Benchmarks);
    * ``"while"`` — stops at ``iters``, at convergence (largest update ≤ ``config.tol``) or at the
      first non-finite update. Under vmap every lane runs until the slowest has stopped;
    * ``"scan"`` — ``max(task_iters, legible_iters)`` iterations of a static loop, the ones past
      ``iters`` masked: reverse-mode differentiable through the iterations.

    In "fixed" and "scan" a lane whose update turns non-finite keeps its last finite point.

    Returns:
        ``(x, iterations, status, f(x))``; on a non-finite result ``x0`` and NONFINITE_FALLBACK.
    """
    iters = jnp.asarray(iters, jnp.int32)
    lr0 = jnp.asarray(config.learning_rate if learning_rate is None else learning_rate, jnp.float32)
    if config.optimizer == "newton":
        init = _newton_init

        def update(x, s, i):
            x_new, s, step = _newton_update(f, x, s)
            return x_new - x, s, step
    elif config.optimizer == "lbfgs":
        opt = optax.lbfgs()
        vag = optax.value_and_grad_from_state(f)
        init = opt.init

        def update(x, s, i):
            v, g = vag(x, state=s)
            u, s = opt.update(g, s, x, value=v, grad=g, value_fn=f)
            return u, s, jnp.max(jnp.abs(u))
    else:
        opt = optax.scale_by_adam()
        precond = smoothing_preconditioner(x0.shape[0])
        init = opt.init

        def update(x, s, i):
            u, s = opt.update(precond @ jax.grad(f)(x), s, x)
            lr = lr0 * 0.05 ** (i.astype(jnp.float32) / iters.astype(jnp.float32))
            u = -lr * u
            return u, s, jnp.max(jnp.abs(u))

    def body(c):
        x, s, i, _ = c
        u, s, step = update(x, s, i)
        return x + u, s, i + 1, step

    def guarded(c):
        """One iteration; a lane whose update is non-finite keeps its last finite point (and stops moving)."""
        new = body(c)
        live = jnp.isfinite(new[3]) & jnp.all(jnp.isfinite(new[0]))
        return jax.tree_util.tree_map(lambda a, b: jnp.where(live, a, b), new, c)

    carry0 = (x0, init(x0), jnp.int32(0), jnp.float32(1e9))
    if config.loop == "fixed":
        # A traced trip count shared by every lane: the loop's predicate is not batched under vmap,
        # so no lane waits on another's convergence test and no carry is masked per iteration.
        x, s, i, step = jax.lax.fori_loop(0, iters, lambda _, c: guarded(c), carry0)
    elif config.loop == "scan":
        def scan_body(k, c):
            return jax.tree_util.tree_map(lambda a, b: jnp.where(k < iters, a, b), guarded(c), c)

        n_max = max(config.task_iters, config.legible_iters)
        x, s, i, step = jax.lax.fori_loop(0, n_max, scan_body, carry0)
    else:
        def cond(c):
            _, _, i, step = c
            return (i < iters) & (step > config.tol) & jnp.isfinite(step)

        x, s, i, step = jax.lax.while_loop(cond, body, carry0)
    fx = s.fx if config.optimizer == "newton" else f(x)  # Newton carries f at its accepted point
    ok = jnp.all(jnp.isfinite(x)) & jnp.isfinite(fx)
    status = jnp.where(~ok, Status.NONFINITE_FALLBACK,
                       jnp.where(step <= config.tol, Status.CONVERGED, Status.MAX_ITERATIONS))
    return jnp.where(ok, x, x0), i, status.astype(jnp.int32), fx


def prune_iteration(config: PlannerConfig, iters, warm=False) -> jax.Array:
    r"""k, the iterations that every legible lane runs before the pruning (``config.prune_keep``):
    :math:`k = \lceil p N \rceil` with p = ``config.prune_at`` in a cold plan, and in a warm replan (``warm``,
    may be traced) only with ``config.prune_warm``; otherwise N (no pruning).

    Args:
        config: Static config (``prune_at``, ``prune_warm``).
        iters: N, the optimisation's iterations (may be traced).
        warm: ``()`` bool, whether this is a warm replan (may be traced).

    Returns:
        ``()`` int32.
    """
    iters = jnp.asarray(iters, jnp.int32)
    k = jnp.minimum(jnp.ceil(config.prune_at * iters.astype(jnp.float32)).astype(jnp.int32), iters)
    return k if config.prune_warm else jnp.where(warm, iters, k)


def _adam_lanes(f, x0: jax.Array, aux, config: PlannerConfig, iters, learning_rate=None, keep=None,
                protect=None, keep_after=None):
    r"""Adam on every lane at once: ``fixed`` iterations of one loop over a ``(B, n, 2)`` batch.

    The same update as :func:`_minimise`'s ``"adam"`` with ``loop="fixed"``, lane by lane,
    but the loop is written over the batch and only the gradient is vmapped:

    .. math:: g_b = A^{-1} \nabla_x f(x_b; a_b),\qquad x_b \leftarrow x_b - \eta_i\,\mathrm{Adam}(g_b),
              \qquad \eta_i = \eta_0\, 0.05^{i / N}

    (A the CHOMP preconditioner, :func:`smoothing_preconditioner`). Adam is elementwise, so the lanes
    never mix. Vmapping the gradient rather than the whole loop means the loop is traced once, not
    re-traced by the batching rule of ``while_loop``, and its predicate is the shared counter.

    With ``keep`` (successive pruning, ``PlannerConfig.prune_keep``), every lane runs the first
    :math:`k = \lceil p N \rceil` iterations (p = ``config.prune_at``); then only the ``keep`` lanes of lowest
    :math:`f(x_b)`, the ``protect`` lane always among them, run iterations k..N−1 (a second loop over a
    ``(keep, n, 2)`` batch, so a pruned lane costs nothing more), on the same schedule :math:`\eta_i`. The
    others return their iterate at k. A kept lane's iterates are those it would have had without pruning.

    Args:
        f: ``f(x, a) -> ()`` with x ``(n, 2)`` and a one lane of ``aux``.
        x0: ``(B, n, 2)`` starts.
        aux: Pytree with leading axis B (per-lane data, e.g. the goal), or None.
        config: Static config (``learning_rate``, ``tol``, ``prune_at``).
        iters: Iterations N (may be traced; the same for every lane).
        learning_rate: Initial step size, m (default ``config.learning_rate``; may be traced).
        keep: Static number of lanes that run all N iterations; None or 0 (or ≥ B): every lane.
        protect: ``()`` int32 lane that is always kept (the warm start of the hysteresis), or None; a value
            outside 0..B−1 protects none.
        keep_after: ``()`` int32 k, the iterations every lane runs (may be traced; ≥ ``iters``: no pruning), or
            None for :func:`prune_iteration`.

    Returns:
        ``(x (B, n, 2), iterations (B,), status (B,), f(x) (B,))``; a lane with a non-finite
        result returns its start and NONFINITE_FALLBACK. ``iterations`` is N for kept lanes, k for pruned ones.
    """
    iters = jnp.asarray(iters, jnp.int32)
    lr0 = jnp.asarray(config.learning_rate if learning_rate is None else learning_rate, jnp.float32)
    b = x0.shape[0]
    opt = optax.scale_by_adam()
    precond = smoothing_preconditioner(x0.shape[1])
    value_and_grad = jax.vmap(jax.value_and_grad(f), in_axes=(0, None if aux is None else 0))

    def body_of(a, last):
        """Trips ``i < last`` update every lane; trip ``last`` only evaluates f, so the loop carries f at its final
        iterate from the same ``value_and_grad`` and the program holds no separate forward pass of f. The loop
        closes over the lanes' aux (a loop-carried aux would change the program)."""
        def body(i, c):
            x, s, step, _ = c
            n_lanes = x.shape[0]
            fx, g = value_and_grad(x, a)
            u, s_new = opt.update(jnp.einsum("ij,bjd->bid", precond, g), s, x)
            frac = i.astype(jnp.float32) / jnp.maximum(iters, 1).astype(jnp.float32)
            u = -(lr0 * 0.05 ** frac) * u
            x_new = x + u
            step_new = jnp.max(jnp.abs(u), axis=(1, 2))
            # a non-finite lane stops; nothing moves on the value-only trip
            live = (i < last) & jnp.isfinite(step_new) & jnp.all(jnp.isfinite(x_new), axis=(1, 2))
            live_only = lambda new, old: (jnp.where(live.reshape((n_lanes,) + (1,) * (new.ndim - 1)), new, old)
                                          if new.ndim else new)
            s_new = jax.tree_util.tree_map(lambda n_, o_: live_only(n_, o_) if n_.ndim and n_.shape[0] == n_lanes
                                           else jnp.where(i < last, n_, o_), s_new, s)  # Adam's shared count
            return live_only(x_new, x), s_new, jnp.where(live, step_new, step), fx
        return body

    carry = (x0, opt.init(x0), jnp.full((b,), 1e9, jnp.float32), jnp.full((b,), jnp.inf, jnp.float32))
    if not keep or keep >= b:  # no pruning (keep None or 0, or every lane kept)
        x, _, step, fx = jax.lax.fori_loop(0, iters + 1, body_of(aux, iters), carry)
        lane_iters = jnp.broadcast_to(iters, (b,))
    else:
        # Successive pruning: every lane runs the first ceil(prune_at · iters) iterations, then only the
        # `keep` lanes with the lowest f (the protected lane first) run the rest; the others stop there.
        k = prune_iteration(config, iters) if keep_after is None else jnp.minimum(jnp.asarray(keep_after, jnp.int32),
                                                                                   iters)
        x1, s1, step1, f1 = jax.lax.fori_loop(0, k + 1, body_of(aux, k), carry)
        score = jnp.where(jnp.isfinite(f1), f1, jnp.inf)
        if protect is not None:
            score = jnp.where(jnp.arange(b) == protect, -jnp.inf, score)
        _, idx = jax.lax.top_k(-score, keep)
        take = lambda t: jax.tree_util.tree_map(lambda v: v[idx] if v.ndim and v.shape[0] == b else v, t)
        x2, _, step2, f2 = jax.lax.fori_loop(k, iters + 1, body_of(take(aux), iters),
                                             (x1[idx], take(s1), step1[idx], f1[idx]))
        x, step, fx = x1.at[idx].set(x2), step1.at[idx].set(step2), f1.at[idx].set(f2)
        lane_iters = jnp.full((b,), k, jnp.int32).at[idx].set(iters)
    ok = jnp.all(jnp.isfinite(x), axis=(1, 2)) & jnp.isfinite(fx)
    status = jnp.where(~ok, Status.NONFINITE_FALLBACK,
                       jnp.where(step <= config.tol, Status.CONVERGED, Status.MAX_ITERATIONS)).astype(jnp.int32)
    return jnp.where(ok[:, None, None], x, x0), lane_iters, status, fx


def _minimise_lanes(f, x0: jax.Array, aux, config: PlannerConfig, iters, learning_rate=None, keep=None,
                    protect=None, keep_after=None):
    """:func:`_minimise` for a ``(B, n, 2)`` batch of starts, ``f(x, a)`` with per-lane ``aux`` (or None).

    Adam with ``loop="fixed"`` (the default) runs :func:`_adam_lanes`, pruned to ``keep`` lanes with
    ``protect`` kept; every other combination vmaps :func:`_minimise` over the lanes to the end (L-BFGS's line
    search and Newton's trust region are per lane) and ignores ``keep``.
    """
    if config.optimizer == "adam" and config.loop == "fixed":
        return _adam_lanes(f, x0, aux, config, iters, learning_rate, keep, protect, keep_after)
    one = lambda x, a: _minimise(lambda y: f(y, a), x, config, iters, learning_rate)
    return jax.vmap(one, in_axes=(0, None if aux is None else 0))(x0, aux)


def solve_lanes(f, x0: jax.Array, aux, params, config: PlannerConfig, iters, learning_rate=None, *, keep=None,
                protect=None, keep_after=None):
    r"""Minimise ``f(x, a_b, p)`` over every lane b; the result's derivatives are those of the minimiser.

    The solve itself is :func:`_minimise_lanes`. With ``config.derivative == "implicit"`` (default) its
    tangents come from the optimality condition :math:`\nabla_x f(x^*, a, p) = 0` instead of from the
    iterations (implicit function theorem; per lane, the dense Hessian from 2n products of one linearisation
    of ∇ₓf, and a symmetric eigendecomposition):

    .. math:: \dot x^* = -|H|^{-1}\, \partial_{(a,p)} \nabla_x f(x^*, a, p)\,[\dot a, \dot p],\qquad
              H = \nabla^2_x f(x^*, a, p) = V \Lambda V^\top,\
              |H|^{-1} = V \operatorname{diag}\big(1 / \max(|\lambda_i|, 10^{-3} \max_j |\lambda_j|)\big) V^\top

    and :math:`\dot f = \langle \nabla_x f, \dot x^* \rangle + \partial_{(a,p)} f\,[\dot a, \dot p]`. A
    warm start has no tangent: at a minimum the start does not matter. C_LA is not convex, so H is taken
    in absolute value (as the saddle-free Newton step, :func:`_newton_direction`), with its small
    eigenvalues floored: a flat direction gets a bounded tangent, not an infinite one. The iterations are
    never differentiated, so forward mode (``jax.jvp``) and reverse mode (``jax.grad``, through the
    linear tangent rule) both work with every optimiser and loop, and a tangent does not grow with the
    iteration count as one taken through Adam's normalised steps does (on the closed loop of
    :func:`legibot_jax.rollout.objective` those reached 10¹³–10³⁰, or NaN). ``"unrolled"``
    differentiates the iterations themselves (forward mode; reverse mode with ``loop = "scan"``).

    Args:
        f: ``f(x, a, p) -> ()`` with x ``(n, 2)``, a one lane of ``aux`` and p ``params``; it must not
            close over traced values (pass them in ``params``).
        x0: ``(B, n, 2)`` starts (no tangent).
        aux: Pytree with leading axis B, or None.
        params: Pytree shared by every lane (the scene, the weights, the expected paths).
        config: Static config.
        iters: Iterations (may be traced). learning_rate: as :func:`_minimise_lanes` (no tangent).
        keep: Static lanes kept after ``config.prune_at`` of the iterations (:func:`_adam_lanes`), or None.
        protect: ``()`` int32 lane always kept, or None (no tangent).
        keep_after: ``()`` int32 iterations before the pruning, or None (:func:`prune_iteration`; no tangent).

    Returns:
        ``(x (B, n, 2), iterations (B,), status (B,), f(x) (B,))`` as :func:`_minimise_lanes`.
    """
    if config.derivative == "unrolled":
        return _minimise_lanes(lambda x, a: f(x, a, params), x0, aux, config, iters, learning_rate, keep, protect,
                               keep_after)
    lr = jnp.asarray(config.learning_rate if learning_rate is None else learning_rate, jnp.float32)
    return _implicit_solve(f, config, keep, x0, aux, params, jnp.asarray(iters, jnp.int32), lr, protect, keep_after)


@partial(jax.custom_jvp, nondiff_argnums=(0, 1, 2))
def _implicit_solve(f, config, keep, x0, aux, params, iters, lr, protect, keep_after):
    return _minimise_lanes(lambda x, a: f(x, a, params), jax.lax.stop_gradient(x0), aux, config, iters, lr,
                           keep, protect, keep_after)


#: Floor of |λ| in :func:`solve_lanes`'s implicit tangent, relative to the largest |λ|.
IMPLICIT_EIG_FLOOR = 1e-3


def _implicit_solve_jvp(f, config, keep, primals, tangents):
    x0, aux, params, iters, lr, protect, keep_after = primals
    _, daux, dparams, _, _, _, _ = tangents
    out = _implicit_solve(f, config, keep, x0, aux, params, iters, lr, protect, keep_after)
    x, its, status, fx = out
    ok = status != Status.NONFINITE_FALLBACK
    # Only the inputs with a tangent are linearised: the rest (symbolic zeros: the map grid, the masks, the
    # scene's static parts) stay constants, and no zero tangent is built for them.
    is_zero = lambda t: isinstance(t, jax.custom_derivatives.SymbolicZero)  # noqa: E731
    a_leaves, a_tree = jax.tree_util.tree_flatten(aux)
    p_leaves, p_tree = jax.tree_util.tree_flatten(params)
    da = jax.tree_util.tree_leaves(daux, is_leaf=is_zero)
    dp = jax.tree_util.tree_leaves(dparams, is_leaf=is_zero)
    live = lambda leaves, ts: [k for k, (v, t) in enumerate(zip(leaves, ts))  # noqa: E731
                               if not is_zero(t) and jnp.issubdtype(jnp.asarray(v).dtype, jnp.inexact)]
    ia, ip = live(a_leaves, da), live(p_leaves, dp)

    def lane(xb, a_b, ta_b, okb):
        n = xb.shape[0]

        def vg(y, a_live, p_live):
            al, pl = list(a_b), list(p_leaves)
            for k, v in zip(ia, a_live):
                al[k] = v
            for k, v in zip(ip, p_live):
                pl[k] = v
            return jax.value_and_grad(f)(y, jax.tree_util.tree_unflatten(a_tree, al),
                                         jax.tree_util.tree_unflatten(p_tree, pl))

        (_, g), lin = jax.linearize(vg, xb, [a_b[k] for k in ia], [p_leaves[k] for k in ip])
        tp = [dp[k] for k in ip]
        zero_a = [jnp.zeros_like(t) for t in ta_b]
        zero_p = [jnp.zeros_like(t) for t in tp]
        eye = jnp.eye(2 * n, dtype=xb.dtype).reshape(2 * n, n, 2)
        h = jax.vmap(lambda e: lin(e, zero_a, zero_p)[1])(eye).reshape(2 * n, 2 * n)  # Hessian columns
        df_p, rhs = lin(jnp.zeros_like(xb), ta_b, tp)
        step, finite = abs_inverse(0.5 * (h + h.T), rhs.reshape(-1), IMPLICIT_EIG_FLOOR, tiny=1e-12)
        solvable = okb & finite  # primal only: the rule stays linear
        dx = jnp.where(solvable, -step.reshape(n, 2), 0.0)
        return dx, df_p + jnp.sum(g * dx)

    dx, dfx = jax.vmap(lane)(x, a_leaves, [da[k] for k in ia], ok)
    no_tangent = lambda a: np.zeros(a.shape, jax.dtypes.float0)  # noqa: E731 (integer outputs)
    return out, (dx, no_tangent(its), no_tangent(status), jnp.where(ok, dfx, 0.0))


_implicit_solve.defjvp(_implicit_solve_jvp, symbolic_zeros=True)


def _with_robot(scene: Scene, x: jax.Array) -> jax.Array:
    return jnp.concatenate([scene.robot_xy[None], x], axis=0)


def predict_expected_paths(scene: Scene, weights: Weights, config: PlannerConfig,
                           init: jax.Array | None = None, iters=None,
                           learning_rate=None) -> tuple[jax.Array, jax.Array]:
    r"""The observer's expected path to every goal: ξ̃^G = argmin_ξ C_Task(ξ; G), vmapped over goals.

    Args:
        scene: Scene.
        weights: Task weights (λ are unused here).
        config: Static config.
        init: ``(G, w+1, 2)`` initial paths; straight lines when None.
        iters: Iteration cap (default ``config.task_iters``; may be traced).
        learning_rate: Adam's initial step size, m (default ``config.learning_rate``; may be traced).

    Returns:
        ``(G, w+1, 2)`` paths (masked goal slots hold a finite, meaningless path) and ``(G,)`` status.
    """
    if init is None:
        init = straight_paths(scene, weights, config)
    def f(x, goal, p):
        sc, w = p
        empty = jnp.zeros((0, config.horizon + 1, 2), jnp.float32)
        return costs.task_cost(_with_robot(sc, x), sc, w, costs.CostContext(goal, empty), config)

    x, _, st, _ = solve_lanes(f, init[:, 1:], scene.goals, (scene, weights), config,
                              config.task_iters if iters is None else iters, learning_rate)
    return jax.vmap(lambda xi: _with_robot(scene, xi))(x), st


def legible_starts(scene: Scene, expected: jax.Array, config: PlannerConfig) -> jax.Array:
    """Starts for the legible optimiser: ξ̃^{G*} plus lateral offsets to the left and right.

    Offset k·``start_offset`` (k = ±1, ±2, …) is applied perpendicular to the
    robot→G* direction with a ramp-and-hold profile, so one start can pass an
    obstacle on the side opposite to the expected path (the paper's Fig. 5).

    Returns:
        ``(n_starts, w+1, 2)``.
    """
    base = expected[scene.target]
    d = scene.goals[scene.target] - scene.robot_xy
    u = d / safe_norm(d)
    perp = jnp.stack([-u[1], u[0]])
    n = config.n_starts
    ks = jnp.array([0] + [s * (i // 2 + 1) for i, s in zip(range(n - 1), [1, -1] * n)], jnp.float32)
    t = jnp.arange(config.horizon + 1, dtype=jnp.float32) / config.horizon
    prof = jnp.sin(0.5 * jnp.pi * jnp.clip(2.0 * t, 0.0, 1.0))
    return base[None] + (ks[:, None, None] * config.start_offset * prof[None, :, None]) * perp


#: Two start lanes whose shifted paths are everywhere within this distance are duplicates, m:
#: :func:`reseed_duplicates` gives all but one of them a fresh start.
DUPLICATE_DISTANCE = 0.1


def reseed_duplicates(lanes: jax.Array, fresh: jax.Array, keep: jax.Array) -> jax.Array:
    r"""Per-lane warm starts, with every lane that duplicates another replaced by its fresh start.

    Lane s duplicates lane s' when :math:`\max_t \lVert \xi^s_t - \xi^{s'}_t\rVert <` ``DUPLICATE_DISTANCE``.
    In each group of duplicates the lane ``keep`` (the previous plan's) survives, else the lowest index.
    When the lanes have converged onto one homotopy (the obstacle they went around is behind the
    robot), this restores the spread of starts for the next obstacle; a reseeded lane then keeps
    improving over the following replans, warm-started from itself.

    Args:
        lanes: ``(S, w+1, 2)`` the previous plan's lane paths, shifted.
        fresh: ``(S, w+1, 2)`` :func:`legible_starts`.
        keep: ``()`` int32, the lane that must survive.

    Returns:
        ``(S, w+1, 2)``.
    """
    n = lanes.shape[0]
    d = jnp.max(safe_norm(lanes[:, None] - lanes[None]), axis=-1)  # (S, S)
    idx = jnp.arange(n)
    # s' outranks s: s' is the kept lane, or neither is and s' < s
    outranks = (idx[None, :] == keep) | ((idx[:, None] != keep) & (idx[None, :] < idx[:, None]))
    dup = jnp.any((d < DUPLICATE_DISTANCE) & outranks & (idx[:, None] != idx[None, :]), axis=1)
    return jnp.where(dup[:, None, None], fresh, lanes)


#: A robot slower than this, m/s, farther than ``arrive_distance + STALL_DISTANCE`` from G*, has stalled.
STALL_SPEED = 0.1
#: m; see :data:`STALL_SPEED`.
STALL_DISTANCE = 0.1
#: A plan whose first step is slower than this, m/s, stands still (:func:`stall_exit`). A cold plan from rest
#: starts at 0.20–0.39 m/s on the twelve built-in scenarios and ten random restaurants (first step 0.080–0.158 m
#: over Δt = 0.4 s).
STILL_SPEED = 0.05


def stalled(scene: Scene) -> jax.Array:
    r"""Whether the robot has stalled short of its goal: :math:`\lVert v\rVert <` ``STALL_SPEED`` and
    :math:`d(x, G^*) > d_{arrive} +` ``STALL_DISTANCE``.

    A warm replan only tracks the local optimum of each lane. Where they all lead into a dead end (a gap
    between tables that the clearance closes near the goal), the robot slows to a halt; :func:`plan_step`
    then replans cold, from fresh starts with the full iteration counts, once per replan until it moves.

    Returns:
        ``()`` bool.
    """
    far = safe_norm(scene.robot_xy - scene.goals[scene.target]) > scene.arrive_distance + STALL_DISTANCE
    return (safe_norm(scene.robot_vel) < STALL_SPEED) & far


def stall_exit(scene: Scene, path: jax.Array, config: PlannerConfig) -> jax.Array:
    r"""Whether a stalled robot's legible plan stands still: :func:`stalled` and
    :math:`\lVert \xi_1 - \xi_0\rVert <` ``STILL_SPEED`` · Δt.

    In a tight gap C_LA's optimum can stand still, from a cold start as from a warm one: on random-s1000-008
    the robot came to rest 0.14 m from a table, where C_Sim's pull on the first waypoint (+17.9, +9.8) balanced
    those of the limits (−13.9, −10.7) and the obstacle term (−9.2, +3.8), the first step was under 0.1 mm, and
    the robot stayed until its timeout (from 1 or 2 of 14 starts 1 µm–2 mm apart, before 2026-12-25). Then
    :func:`optimize_legible` returns the expected path to G* (ξ̃^{G*}, C_Task's optimum) instead, with status
    ``Status.STALL_EXIT``, and puts it in the chosen lane for the next warm replan; once the robot moves faster
    than ``STALL_SPEED`` the legible plans resume. A robot's first plan, from rest, is not affected where its
    cold plan starts moving (every built-in scenario's does, at 0.20–0.39 m/s).

    Args:
        scene: Scene.
        path: ``(w+1, 2)`` the chosen legible path.
        config: Static config (``dt``).

    Returns:
        ``()`` bool.
    """
    return stalled(scene) & (safe_norm(path[1] - path[0]) < STILL_SPEED * config.dt)


def optimize_legible(scene: Scene, weights: Weights, expected: jax.Array, config: PlannerConfig,
                     warm_path: jax.Array | None = None, iters=None, *, warm_lanes: jax.Array | None = None,
                     warm_lane: jax.Array | None = None, learning_rate=None, prune_after=None) -> Plan:
    r"""Minimise C_LA (Eq. 8) from every start (vmapped) and keep the best.

    .. math:: \xi^* = \arg\min_\xi\ C_{Task}(\xi) + \lambda_{sim} C_{Sim}(\xi) + \lambda_{fov} C_{FOV}(\xi)

    The best start is the one with the lowest surrogate C_LA among those that
    are finite and collision-free (any start if none is). The warm start wins
    ties within ``config.switch_margin`` (relative), so the robot does not hop
    between homotopies (sides of an obstacle, bends) from one replan to the next.
    With ``config.prune_keep`` (default 0: off) only that many lanes, the warm one and those of lowest C_LA
    after ``config.prune_at`` of the iterations, run the rest (:func:`_adam_lanes`): starts that cannot win stop
    early. ``prune_after`` sets that iteration (:func:`plan_step`: cold plans only, unless ``config.prune_warm``).

    Two ways to warm-start:

    * ``warm_lanes`` — every lane starts from its own previous result (``Plan.candidates``, shifted),
      so each one only tracks its local optimum and a few iterations suffice; ``warm_lane`` (the
      previous plan's ``start``) is the warm start of the hysteresis. Used by :func:`plan_step`.
    * ``warm_path`` — one extra lane holding the previous path; the other lanes start fresh.

    Args:
        scene: Scene.
        weights: Weights.
        expected: ``(G, w+1, 2)`` expected paths from :func:`predict_expected_paths`.
        config: Static config.
        warm_path: ``(w+1, 2)`` extra start (the previous plan, shifted), or None.
        iters: Iteration cap per start (default ``config.legible_iters``; may be traced).
        warm_lanes: ``(n_starts, w+1, 2)`` the lanes' starts (replacing :func:`legible_starts`), or None.
        warm_lane: ``()`` int32 lane of the hysteresis, or -1 for none (default: the ``warm_path`` lane
            if given, else none).
        learning_rate: Adam's initial step size, m (default ``config.learning_rate``; may be traced).
        prune_after: ``()`` int32 iterations every lane runs before the pruning (may be traced), or None: a cold
            plan's (:func:`prune_iteration`). Only with ``config.prune_keep``.

    Returns:
        Plan (``expected_paths`` = ``expected``; ``candidates`` every lane's path).
    """
    starts = legible_starts(scene, expected, config) if warm_lanes is None else warm_lanes
    n_lanes = starts.shape[0]
    if warm_path is not None:
        starts = jnp.concatenate([starts, warm_path[None]], axis=0)
        warm_lane = jnp.int32(n_lanes) if warm_lane is None else warm_lane
    ctx = costs.CostContext(scene.goals[scene.target], expected)

    def f_of(x, _, p):
        sc, w, c = p
        return costs.legible_cost(_with_robot(sc, x), sc, w, c, config)

    xs, its, sts, scores = solve_lanes(f_of, starts[:, 1:], None, (scene, weights, ctx), config,
                                       config.legible_iters if iters is None else iters, learning_rate,
                                       keep=config.prune_keep, keep_after=prune_after,
                                       protect=warm_lane if config.prune_keep else None)
    paths = jax.vmap(lambda xi: _with_robot(scene, xi))(xs)
    clears = jax.vmap(lambda p: costs.min_clearance(p, scene, config))(paths)
    finite = jnp.isfinite(scores) & (sts != Status.NONFINITE_FALLBACK)
    safe = finite & (clears >= 0.0)
    if warm_lane is not None:  # hysteresis: another start must beat the warm start by switch_margin
        is_warm = jnp.arange(starts.shape[0]) == warm_lane
        scores = scores - is_warm * config.switch_margin * jnp.abs(scores)
    rank = jnp.where(safe, scores, jnp.where(finite, 1e6 + scores, jnp.inf))
    best = jnp.argmin(rank)
    path = paths[best]
    status = jnp.where(jnp.any(finite), sts[best], Status.NONFINITE_FALLBACK).astype(jnp.int32)
    path = jnp.where(jnp.any(finite), path, starts[0])
    # A stalled robot whose plan stands still follows the expected path to G* instead (stall_exit)
    task_path = expected[scene.target]
    exit_ = stall_exit(scene, path, config) & jnp.all(jnp.isfinite(task_path))
    path = jnp.where(exit_, task_path, path)
    status = jnp.where(exit_, Status.STALL_EXIT, status).astype(jnp.int32)
    report = costs.breakdown(path, scene, weights, ctx, config, exact=True)
    report["min_clearance"] = costs.min_clearance(path, scene, config)
    lanes = jnp.where(finite[:, None, None], paths, starts)[:n_lanes]
    # the next warm replan goes on from the path the robot follows, in the chosen lane
    lane = jnp.minimum(best, n_lanes - 1)  # best = n_lanes is the extra warm_path lane, which is no candidate
    lanes = lanes.at[lane].set(jnp.where(exit_ & (best < n_lanes), task_path, lanes[lane]))
    return Plan(path=path, expected_paths=expected, costs=report, status=status,
                iterations=its[best], start=best.astype(jnp.int32), candidates=lanes)


@xla.jit(static_argnames=("config",))
def plan_step(scene: Scene, weights: Weights, warm_path: jax.Array, warm_expected: jax.Array,
              has_warm: jax.Array, elapsed: jax.Array, warm_candidates: jax.Array | None = None,
              warm_start: jax.Array | None = None, active: jax.Array | None = None, *,
              config: PlannerConfig) -> Plan:
    """One replanning step, jitted once per ``config``: predict, then optimise.

    Warm-started steps (``has_warm``) run ``config.warm_iters`` iterations per optimisation (task
    and legible) at Adam step size ``config.warm_learning_rate`` instead of the cold
    ``task_iters`` / ``legible_iters`` at ``learning_rate``: every expected path starts from its own
    previous solution, and with ``warm_candidates`` every legible lane from its own previous result
    (``config.warm_start == "lanes"``; duplicates reseeded, :func:`reseed_duplicates`), shifted by ``elapsed``. The counts are traced
    values, so warm and cold steps share one compiled program. A robot that has :func:`stalled` short
    of its goal gets a cold step even when ``has_warm``. With ``config.prune_keep`` the legible starts of a cold
    step (and of a warm one with ``config.prune_warm``) are pruned after :func:`prune_iteration` iterations.

    Args:
        scene: Scene (robot at its current state).
        weights: Weights (dynamic: changing them never recompiles).
        warm_path: ``(w+1, 2)`` the previous plan's path (ignored unless ``has_warm``).
        warm_expected: ``(G, w+1, 2)`` the previous plan's expected paths.
        has_warm: ``()`` bool.
        elapsed: ``()`` seconds since the previous plan was made (the shift).
        warm_candidates: ``(n_starts, w+1, 2)`` the previous plan's lanes (``Plan.candidates``), used with
            ``config.warm_start == "lanes"``; otherwise (or None) the legible step adds the shifted
            ``warm_path`` as one extra lane to fresh starts.
        warm_start: ``()`` int32 the previous plan's ``start`` (with ``warm_candidates``).
        active: ``()`` bool, or None (True). False: nobody needs this plan (a closed-loop rollout that has
            ended), so it runs no optimiser iterations and returns its starts. Under ``vmap`` the iteration
            loops run as long as the longest lane's, so an ended rollout that would otherwise plan cold (it
            never planned, or it stalled short of its goal) no longer holds its batch at the cold counts.
        config: Static config.

    Returns:
        Plan. Its status is the worse of the expected-path and legible statuses
        when either fell back on non-finite values.
    """
    steps = elapsed / config.dt
    straight = straight_paths(scene, weights, config)
    shift = jax.vmap(lambda p: shift_path(p, steps, scene.robot_xy))
    has_warm = has_warm & ~stalled(scene)  # a stalled robot gets a cold replan: fresh starts, full iterations
    init_exp = jnp.where(has_warm, shift(warm_expected), straight)
    task_cap = jnp.where(has_warm, min(config.warm_iters, config.task_iters), config.task_iters)
    legible_cap = jnp.where(has_warm, min(config.warm_iters, config.legible_iters), config.legible_iters)
    if active is not None:
        task_cap, legible_cap = jnp.where(active, task_cap, 0), jnp.where(active, legible_cap, 0)
    lr = jnp.where(has_warm, config.warm_learning_rate, config.learning_rate)
    expected, exp_status = predict_expected_paths(scene, weights, config, init_exp, iters=task_cap,
                                                  learning_rate=lr)
    prune_after = prune_iteration(config, legible_cap, has_warm) if config.prune_keep else None
    if warm_candidates is None or config.warm_start == "path":
        warm = jnp.where(has_warm, shift_path(warm_path, steps, scene.robot_xy), expected[scene.target])
        plan = optimize_legible(scene, weights, expected, config, warm_path=warm, iters=legible_cap,
                                warm_lane=jnp.where(has_warm, config.n_starts, -1), learning_rate=lr,
                                prune_after=prune_after)
    else:
        fresh = legible_starts(scene, expected, config)
        keep = jnp.clip(jnp.asarray(warm_start, jnp.int32), 0, config.n_starts - 1)
        lanes = jnp.where(has_warm, reseed_duplicates(shift(warm_candidates), fresh, keep), fresh)
        plan = optimize_legible(scene, weights, expected, config, iters=legible_cap, warm_lanes=lanes,
                                warm_lane=jnp.where(has_warm, keep, -1), learning_rate=lr, prune_after=prune_after)
    exp_bad = jnp.any((exp_status == Status.NONFINITE_FALLBACK) & scene.goal_mask)
    status = jnp.where(exp_bad, Status.NONFINITE_FALLBACK, plan.status).astype(jnp.int32)
    return plan._replace(status=status)


def baseline_weights(weights: Weights) -> Weights:
    """The baseline planner: the same pipeline with every legibility λ set to 0 (λ_sim = λ_fov = 0 and any
    registered legibility term's, :func:`legibot_jax.registry.baseline`)."""
    return registry.baseline(weights)