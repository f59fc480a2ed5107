r"""A collision safety filter on velocity commands, independent of the planner's cost.

Whatever the weights (a λ_sim of 10⁹, an obstacle weight of 0), the planner's path is only a
suggestion: every command the controller sends first passes :func:`safe_command`, which lets it
through only if the robot can still **stop without contact** after executing it.

The check is a short rollout of the drive's own model. Candidate commands are the requested one with
its linear part scaled by each of ``scales`` (1, 0.75, …, 0), and (holonomic drives) the same scales of the
request *sliding* along the nearest obstacle: its velocity component into the obstacle (along the clearance
field's normal, :func:`clearance_normal`) removed. For each candidate the rollout applies it
for one control step, then brakes as hard as the limits allow (a command of zero clamped by
:func:`~legibot_jax.control.controller.clamp_twist` every step, exactly what
:class:`~legibot_jax.robot.sim_base.SimulatedBase` does with a stop command) until the robot is at rest. The candidate is *safe* when the robot's disc keeps a clearance of at least

.. math:: c_{min} = \min(\text{margin},\; c_0)

at every step of that rollout, with :math:`c_0` the clearance now (so that a robot that is already
closer than ``margin``, e.g. because a person stepped up to it, may move away or slide along, but never
closer). Obstacles are the static circles, wall segments and distance grid, and people's bodies where
they are now; the clearance is the package's one :func:`~legibot_jax.obstacles.disc_clearance`
(re-exported here with :class:`~legibot_jax.obstacles.Obstacles`). The safe candidate of most progress along
the request is sent (the request itself when it is safe, then the larger scales; a slide where it gets further
than slowing down); when none is safe (a person walks into the robot), the candidate with the largest
worst-case clearance is sent, which is braking.

Why slide: the planner's obstacle cost is soft, so a plan may pass a clutter disc a centimetre or two
inside the filter's margin. Scaled copies of such a request all bring the robot closer than the margin,
so a scale-only filter stops it there, the replan from the standing robot points the same way, and the
robot waits for good (a deadlock between plan and filter; ``tests/test_safety_slide.py``). The sliding
candidate keeps the request's motion along the obstacle and drops the part into it, as a bumper-guided
robot would; a request straight at an obstacle has nothing to slide along and still stops.

People are checked where they stand, not where they are predicted to walk: avoiding a walker is the
planner's job (it predicts people at their velocity), while the filter's job is that the robot itself
never moves into a body. Braking for a walker's *predicted* path would park the robot in it, and a
scripted walker that does not react then walks into the robot (``disc_clearance`` still accepts
circle velocities, and :class:`SafetyFilter` takes ``predict_people=True``, for callers that want it).

Because braking from a safe command is the next step of its own rollout, a robot that starts safe stays
safe among static obstacles: the filter never drives it into contact (exactly so for the simulated base,
whose integrator the rollout reuses; for a real drive up to its tracking error, which ``margin`` covers).

Everything here is written once for ``numpy`` and ``jax.numpy`` (the ``xp`` argument), as the
controller's ``follow``/``clamp_twist`` and the base's ``integrate_twist`` are: the Python loop calls
:func:`safe_command` with numpy on the exact obstacle lists, the JAX closed-loop rollout
(:mod:`legibot_jax.rollout`) calls the same function with ``jax.numpy`` on fixed-capacity, masked
obstacles. The rollout (:func:`stopping_rollout`) has a fixed step count; the only data-dependent
branches of :func:`safe_command` are its fast path (nothing within reach, :func:`reach_bound`: the same
answer without the rollouts; traced, a ``lax.cond`` taken for a whole ``vmap`` batch at once) and the final
choice, an ``argmax`` under ``where``.
"""

from __future__ import annotations

import math
import jax
import numpy as np

from legibot_jax.geometry import min_last
from legibot_jax.obstacles import PERSON_RADIUS, Obstacles, disc_clearance, scenario_obstacles
from legibot_jax.control.controller import clamp_twist
from legibot_jax.control.kinematics import integrate_twist
from legibot_jax.control.xp import first_last, last_first

__all__ = ["PERSON_RADIUS", "SAFETY_MARGIN", "SAFETY_SCALES", "SLIDE_BOUNCE", "Obstacles", "SafetyFilter",
           "any_in_batch", "braking_steps", "clamp_commands", "clearance_normal", "disc_clearance", "integrate",
           "reach_bound", "safe_command", "stopping_reach", "stopping_rollout"]

#: Scales of the requested linear velocity tried by :func:`safe_command`, largest first.
SAFETY_SCALES = (1.0, 0.75, 0.5, 0.3, 0.15, 0.0)
#: Default clearance the filter keeps between the robot's disc and any obstacle or person, m.
SAFETY_MARGIN = 0.05
#: β of :func:`safe_command`'s sliding candidates: the share of the velocity into an obstacle that is sent
#: back outward (0: slide exactly along it; a little above keeps a robot at the margin off it).
SLIDE_BOUNCE = 0.1
#: Progress a sliding candidate must gain over a scaled one to be preferred (ties go to the request's direction).
SLIDE_PREFERENCE = 1e-3
#: Step of :func:`clearance_normal`'s central differences (numpy, float64), m.
SLIDE_EPS = 1e-6


def clamp_commands(cmd, prev, limits, dt: float, xp=np):
    """:func:`~legibot_jax.control.controller.clamp_twist` on a batch: ``(..., 3)`` (vx, vy, ω) → clamped."""
    f = np.float64 if xp is np else None
    cmd, prev = xp.asarray(cmd, dtype=f), xp.asarray(prev, dtype=f)
    if cmd.shape != prev.shape:
        cmd, prev = xp.broadcast_arrays(cmd, prev)
    return first_last(clamp_twist(last_first(cmd, xp), last_first(prev, xp), dt, limits, xp), xp)


def integrate(xy, yaw, cmd, dt: float, xp=np):
    """:func:`~legibot_jax.control.kinematics.integrate_twist` (the simulated base's integrator) on a batch.

    Args:
        xy: ``(..., 2)``; yaw: ``(...)``; cmd: ``(..., 3)`` robot-frame (vx, vy, ω).

    Returns:
        The new ``xy`` and ``yaw``.
    """
    xy1, yaw1 = integrate_twist(last_first(xy, xp), yaw, last_first(cmd, xp), dt, xp)
    return first_last(xy1, xp), yaw1


def braking_steps(limits, dt: float) -> int:
    """Control steps after which a braking robot is at rest from any allowed speed."""
    return int(math.ceil(limits.max_speed / (limits.max_accel * dt))) + 1


def stopping_reach(speed, limits, dt: float, xp=np):
    r"""How far :func:`stopping_rollout` can take the robot from where it starts, for a command of ``speed``, m.

    .. math:: R = dt \sum_{i=0}^{n-1} \max(\lVert v_0\rVert - i\,a_{max}\,dt,\ 0)

    The command moves the robot by at most :math:`\lVert v\rVert dt` in a step (an arc is no shorter
    than its chord), and braking (:func:`clamp_commands` towards 0) takes the speed down by exactly
    :math:`a_{max} dt` a step until it is 0; ``n`` = :func:`braking_steps` + 1 steps. A relative 10⁻⁹ and
    1 nm absorb the float64 rounding of those steps. The clearance is 1-Lipschitz in the position (circles,
    segments), so no sample of the rollout is closer to a static obstacle than the start's clearance
    minus R.

    Args:
        speed: ``‖(v_x, v_y)‖`` of the (clamped) command, m/s.
        limits: The drive's limits.
        dt: Control period, s.
        xp: ``numpy`` (a Python float) or ``jax.numpy`` (traced, in the speed's precision).

    Returns:
        R, m.
    """
    n = braking_steps(limits, dt) + 1
    if xp is np:
        steps = np.maximum(speed - limits.max_accel * dt * np.arange(n), 0.0)
        return float(dt * np.sum(steps)) * (1.0 + 1e-9) + 1e-9
    steps = xp.maximum(speed - limits.max_accel * dt * xp.arange(n, dtype=speed.dtype), 0.0)
    return dt * xp.sum(steps) * (1.0 + 1e-9) + 1e-9


#: Extra clearance, m, that :func:`safe_command`'s traced (float32) fast path asks of :func:`reach_bound`
#: beyond the margin: far above float32's rounding of positions and distances of a few metres (≈ 1e-6 m).
FAST_SLACK = 1e-3


def reach_bound(xy, top, c0, obstacles: Obstacles, radius: float, limits, dt: float, xp=np):
    r"""A lower bound of the clearance along the stopping rollout of the command ``top``, m.

    .. math:: b = c_{far}(q) - L\,R(\lVert v \rVert)

    with R = :func:`stopping_reach` of the command's speed, L = 1 (circles, segments) or √2 when a
    distance grid is read (bilinear interpolation of a 1-Lipschitz field is √2-Lipschitz), and
    :math:`c_{far}` the clearance to the circles grown by their own travel in the rollout's
    ``n·dt`` (a moving disc gets no closer than that), held still; :math:`c_{far} = c_0` without moving
    circles. No position of the rollout is closer to anything than b.

    Args:
        xy: ``(2,)`` position; top: ``(3,)`` the clamped command; c0: clearance at ``xy`` now.
        obstacles, radius, limits, dt: As for :func:`safe_command`.
        xp: ``numpy`` (float64, Python float) or ``jax.numpy`` (traced).

    Returns:
        b, m.
    """
    n = braking_steps(limits, dt) + 1
    lip = math.sqrt(2.0) if obstacles.grid is not None else 1.0
    if xp is np:
        reach = stopping_reach(float(np.hypot(top[0], top[1])), limits, dt) * lip
        cv = np.asarray(obstacles.circle_vel, dtype=np.float64).reshape(-1, 2)
        c_far = c0
        if np.any(cv):
            cr = np.asarray(obstacles.circles, dtype=np.float64).reshape(-1, 3)
            grown = np.c_[cr[:, :2], cr[:, 2] + np.hypot(cv[:, 0], cv[:, 1]) * (dt * n)]
            c_far = disc_clearance(xy, 0.0, obstacles._replace(circles=grown, circle_vel=np.zeros_like(cv)), radius)
        return c_far - reach
    reach = stopping_reach(xp.sqrt(top[0] * top[0] + top[1] * top[1]), limits, dt, xp) * lip
    cr = xp.asarray(obstacles.circles).reshape(-1, 3)
    if cr.shape[0] == 0:
        return c0 - reach
    cv = xp.asarray(obstacles.circle_vel).reshape(-1, 2)
    grown = xp.concatenate([cr[:, :2], (cr[:, 2] + xp.sqrt(xp.sum(cv * cv, axis=-1)) * (dt * n))[:, None]], axis=1)
    still = obstacles._replace(circles=grown, circle_vel=xp.zeros_like(cv))
    return disc_clearance(xy, xp.zeros((), dtype=xy.dtype), still, radius, xp) - reach


@jax.custom_batching.custom_vmap
def any_in_batch(x):
    """``x`` itself; under ``jax.vmap``, whether any member of the batch is True, as one unbatched boolean.

    A ``lax.cond`` on a batched predicate becomes a ``select`` that computes both branches for every member;
    on this predicate it stays a branch, taken for the whole batch (nested vmaps reduce each level).
    """
    return x


@any_in_batch.def_vmap
def _any_in_batch_rule(axis_size, in_batched, x):
    (batched,) = in_batched  # one flag per argument
    return (jax.numpy.any(x, axis=0) if batched else x), False


def stopping_rollout(xy, yaw, cmds, limits, dt: float, xp=np):
    r"""Positions of the robot executing each of ``cmds`` (``(K, 3)``, already clamped) for one step, then braking.

    .. math:: u_0 = \text{cmd}_k,\quad u_{i+1} = \operatorname{clamp}(0;\ u_i),\quad
        q_{i+1} = \operatorname{integrate}(q_i, u_i, dt),\quad i = 0 \ldots n

    Array-generic: a Python loop for numpy, ``lax.scan`` over the same step for ``jax.numpy``. The numpy loop
    stops stepping once every candidate is at rest (all commands exactly 0, a state braking keeps) and repeats
    the last positions: the same numbers, since a zero twist moves the robot by exactly 0.

    Returns:
        ``(K, n + 1, 2)`` positions at the end of each step, ``n = braking_steps(limits, dt)``.
    """
    f = np.float64 if xp is np else None
    cmds = xp.asarray(cmds, dtype=f)
    k = cmds.shape[0]
    pos = xp.broadcast_to(xp.asarray(xy, dtype=cmds.dtype), (k, 2))
    th = xp.broadcast_to(xp.asarray(yaw, dtype=cmds.dtype), (k,))
    zero = xp.zeros_like(cmds)

    def step(state):
        pos, th, cmd = state
        pos, th = integrate(pos, th, cmd, dt, xp)
        return pos, th, clamp_commands(zero, cmd, limits, dt, xp)

    n = braking_steps(limits, dt) + 1
    if xp is np:
        out, state = [], (pos, th, cmds)
        for _ in range(n):
            if not state[2].any():  # every candidate at rest: braking keeps the command 0 and the position
                out.extend([state[0]] * (n - len(out)))  # exactly (q + 0), so the remaining steps are copies
                break
            state = step(state)
            out.append(state[0])
        return np.stack(out, axis=1)

    def body(state, _):
        state = step(state)
        return state, state[0]

    _, out = jax.lax.scan(body, (pos, th, cmds), None, length=n)
    return xp.moveaxis(out, 0, 1)


def clearance_normal(xy, obstacles: Obstacles, radius: float, xp=np):
    r"""Unit outward normal of the clearance field at ``xy``: the direction that leaves the nearest obstacle.

    .. math:: n = \nabla c(q) / \lVert \nabla c(q) \rVert

    with :math:`c` = :func:`disc_clearance` (circles, walls and the grid alike). Array-generic: with
    ``jax.numpy`` the gradient is ``jax.grad`` of the same function (exact, in the input's precision);
    with ``numpy`` central differences in float64, :math:`\partial_x c \approx (c(q + \epsilon e_x) -
    c(q - \epsilon e_x)) / 2\epsilon`, ``ε = SLIDE_EPS`` (their error, ~1e-10, is far below float32's).
    Zero where the field is flat or undefined (no obstacle: ``c = inf``); never NaN.

    Args:
        xy: ``(2,)`` world position, m.
        obstacles, radius: As for :func:`disc_clearance`.
        xp: ``numpy`` or ``jax.numpy``.

    Returns:
        ``(2,)`` world-frame unit vector (or zero).
    """
    if xp is np:
        xy = np.asarray(xy, dtype=np.float64)
        probe = xy[None] + np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]) * SLIDE_EPS
        c = disc_clearance(probe, np.zeros(4), obstacles, radius)
        with np.errstate(invalid="ignore"):  # inf − inf without obstacles: no normal
            g = np.array([c[0] - c[1], c[2] - c[3]]) / (2.0 * SLIDE_EPS)
    else:
        xy = xp.asarray(xy)
        g = jax.grad(lambda q: disc_clearance(q, xp.zeros((), dtype=q.dtype), obstacles, radius, xp))(xy)
    g = xp.where(xp.all(xp.isfinite(g)), g, xp.zeros_like(g))
    norm = xp.sqrt(g[0] * g[0] + g[1] * g[1])
    return xp.where(norm > 1e-6, g / xp.maximum(norm, 1e-6), xp.zeros_like(g))


def safe_command(xy, yaw, cmd, prev, obstacles: Obstacles, radius: float, limits, dt: float, *,
                 margin: float = SAFETY_MARGIN, scales=SAFETY_SCALES, slide: bool = True, active=True, xp=np):
    r"""The command closest to ``cmd`` after which the robot can still stop without contact.

    Two families of candidates, each at every scale :math:`s_k` of ``scales``:

    * the request scaled, :math:`v_k = s_k v` (slowing down along the planned direction);
    * the request **sliding** along the nearest obstacle, :math:`\tilde v_k = s_k \tilde v` with
      :math:`\tilde v = v - (1 + \beta)\min(0, v\cdot n)\, n`: the component of the linear velocity
      into the obstacle (:func:`clearance_normal` n, robot frame) is removed and a fraction
      :math:`\beta` = ``SLIDE_BOUNCE`` of it is sent outward, so that a robot held at the margin moves
      along (and slightly off) a wall or disc instead of stopping. Without it, a robot whose plan keeps
      pointing into an obstacle's margin is refused every scale and stands still for good.

    Every candidate is clamped, :math:`u = \operatorname{clamp}((v_x, v_y, \omega);\ u_{prev})`, and
    rolled out (:func:`stopping_rollout`); it is safe when :math:`\min_i c(q_i) \ge \min(\text{margin}, c_0)`.
    The one sent is the safe candidate of most progress along the request,

    .. math:: k^* = \arg\max_k\ p_k,\qquad p_k = \frac{v_k \cdot v}{\lVert v \rVert^2}
        \;(= s_k \text{ for the scaled family}),\quad \text{sliding: } p_k - 10^{-3}

    (ties and near-ties go to the scaled request, so a request straight into an obstacle still stops),
    else (none safe) :math:`\arg\max_k \min_i c(q_i^{(k)})`, with :math:`c_0` the clearance now.

    Both paths skip the rollouts when nothing is within reach of the request's own stopping rollout
    (:func:`reach_bound` above ``margin``), which gives the same answer: the request, scale 1. With
    ``xp=jax.numpy`` it is traceable: the skip is a ``lax.cond`` (float32: the bound must clear the margin by
    ``FAST_SLACK`` more), whose predicate is reduced over any ``vmap`` batch (:func:`any_in_batch`), so a
    batch skips the rollouts when none of its active members needs them and otherwise rolls out every
    candidate of every member; the choice is an ``argmax``. It is differentiable in ``cmd`` and ``prev`` for a
    fixed choice; the command sent is the same number, bit for bit, whichever branch is taken.

    Args:
        xy: ``(2,)`` robot position now, m; yaw: rad.
        cmd: Requested robot-frame command (vx, vy, ω).
        prev: The command sent at the previous step (for the acceleration limits).
        obstacles: :class:`Obstacles` at this moment.
        radius: Robot disc radius, m.
        limits: :class:`~legibot_jax.control.limits.RobotLimits` of the drive.
        dt: Control period, s.
        margin: Clearance to keep, m.
        scales: Candidate scales of the linear velocity, in any order (for both families).
        slide: Add the sliding family (holonomic drives only: a unicycle's sliding would need a turn,
            which is the controller's; ``False`` is the scale-only filter).
        active: ``jax.numpy`` only: False for a batch member whose command is not used (a rollout that has
            ended), so that it never makes its batch roll out; its command is then the unchecked request.
        xp: ``numpy`` (Python floats for scale and clearance) or ``jax.numpy`` (arrays).

    Returns:
        ``(command (3,), scale, worst clearance of its rollout)``: the command is already clamped to the
        limits; ``scale`` is 1.0 when the request passed unchanged (within the limits), the scale
        :math:`s_k` of the request chosen, ``1 + s_k`` when the filter slid along the obstacle at scale
        :math:`s_k`, or -1.0 when no candidate was safe and the one with the most clearance was taken
        (every value but 1.0 counts as an intervention).
    """
    f = np.float64 if xp is np else None
    xy = xp.asarray(xy, dtype=f)
    cmd = xp.asarray(cmd, dtype=f)
    prev = xp.asarray(prev, dtype=f)
    sc = xp.asarray(np.asarray(scales, np.float64), dtype=cmd.dtype)
    c0 = disc_clearance(xy, xp.zeros(()), obstacles, radius, xp)
    need = xp.minimum(margin, c0)
    first = int(np.argmax(np.asarray(scales)))
    if xp is np:
        # Fast path: nothing within reach of the request's own stopping rollout, which the full check would
        # then find safe and send (no other candidate has more progress): the same command, without the
        # rollouts. See reach_bound.
        top = clamp_commands(np.array([cmd[0] * sc[first], cmd[1] * sc[first], cmd[2]]), prev, limits, dt, xp)
        bound = reach_bound(xy, top, c0, obstacles, radius, limits, dt)
        if bound > margin:
            return top, 1.0, float(bound)
    wz = xp.zeros_like(sc) + cmd[2]
    req = xp.stack([cmd[0] * sc, cmd[1] * sc, wz], axis=1)
    progress, reported = sc, sc
    if slide and limits.kinematics != "unicycle":
        # the sliding request: the component into the nearest obstacle (its normal, robot frame) reflected by β
        nw = clearance_normal(xy, obstacles, radius, xp)
        c, s = xp.cos(yaw), xp.sin(yaw)
        nx, ny = c * nw[0] + s * nw[1], -s * nw[0] + c * nw[1]
        inward = xp.minimum(cmd[0] * nx + cmd[1] * ny, 0.0)
        sx, sy = cmd[0] - (1.0 + SLIDE_BOUNCE) * inward * nx, cmd[1] - (1.0 + SLIDE_BOUNCE) * inward * ny
        vv = cmd[0] * cmd[0] + cmd[1] * cmd[1]
        along = xp.where(vv > 1e-12, (sx * cmd[0] + sy * cmd[1]) / xp.maximum(vv, 1e-12), 0.0)
        req = xp.concatenate([req, xp.stack([sx * sc, sy * sc, wz], axis=1)], axis=0)
        progress = xp.concatenate([sc, sc * along - SLIDE_PREFERENCE])
        reported = xp.concatenate([sc, 1.0 + sc])
    cands = clamp_commands(req, xp.broadcast_to(prev, req.shape), limits, dt, xp)

    def check(cands):
        pos = stopping_rollout(xy, yaw, cands, limits, dt, xp)
        times = dt * xp.arange(1, pos.shape[1] + 1, dtype=pos.dtype)
        worst = min_last(disc_clearance(pos, xp.broadcast_to(times, pos.shape[:2]), obstacles, radius, xp), xp)
        ok = worst >= need - 1e-9
        any_ok = xp.any(ok)
        i = xp.where(any_ok, xp.argmax(xp.where(ok, progress, -xp.inf)), xp.argmax(worst))
        scale = xp.where(any_ok, reported[i], -1.0)
        return cands[i], scale, worst[i]

    if xp is np:
        out, scale, worst = check(cands)
        return out, float(scale), float(worst)
    # The fast path, traced: the request at the top scale (row `first` of the candidates, so the very same
    # numbers) without the rollouts, when it is out of reach of everything (float32: with FAST_SLACK to spare,
    # so that the full check would find it safe too). Under vmap the branch is taken for the whole batch at
    # once: only when no active member needs the rollouts (any_in_batch keeps the predicate unbatched, so the
    # cond stays a cond instead of becoming a select that computes both branches).
    bound = reach_bound(xy, cands[first], c0, obstacles, radius, limits, dt, xp)
    fast = (bound > margin + FAST_SLACK) | ~xp.asarray(active)
    return jax.lax.cond(any_in_batch(jax.lax.stop_gradient(~fast)), check,
                        lambda cands: (cands[first], reported[first], bound), cands)


class SafetyFilter:
    """Applies :func:`safe_command` to every command of the closed loop; counts its interventions.

    Obstacles are the scenario's static map (circles, walls, map grid) plus the people of the latest
    ``/humans`` message on the bus (bodies of ``person_radius``, moving at their velocity); with no
    ``/humans`` yet, the static map only.

    Args:
        scenario: Static map and robot radius.
        bus: The bus (reads ``/humans``), or None for the static map only.
        limits: The drive's limits.
        control_dt: Control period, s.
        margin: Clearance to keep, m.
        person_radius: Body radius of a person, m (default: the largest of 0.3 and the scenario's people).
        predict_people: Move people at their velocity during the rollout (default: where they stand).
    """

    def __init__(self, scenario, bus, limits, control_dt: float, *, margin: float = SAFETY_MARGIN,
                 person_radius: float | None = None, predict_people: bool = False):
        self.predict_people = bool(predict_people)
        self.scenario = scenario
        self.bus = bus
        self.limits = limits
        self.dt = float(control_dt)
        self.margin = float(margin)
        radii = [PERSON_RADIUS] + [float(p.radius) for p in scenario.people]
        self.person_radius = max(radii) if person_radius is None else float(person_radius)
        self._static = scenario_obstacles(scenario)  # the static map, built once (walkers come from /humans)
        self.interventions = 0  # control steps at which the request was slowed or stopped
        self.unsafe = 0  # control steps at which no candidate was safe (braking was sent)

    def obstacles(self, t: float) -> Obstacles:
        """The obstacles at time ``t``: static map plus the latest people, advanced to ``t``."""
        static = self._static
        circles, vel = static.circles, static.circle_vel
        humans = self.bus.latest("/humans") if self.bus is not None else None
        if humans is not None and len(humans.xy):
            hv = np.asarray(humans.vel, dtype=np.float64).reshape(-1, 2)
            hxy = np.asarray(humans.xy, dtype=np.float64).reshape(-1, 2) + max(0.0, t - humans.stamp) * hv
            circles = np.concatenate([circles, np.c_[hxy, np.full(len(hxy), self.person_radius)]])
            vel = np.concatenate([vel, hv if self.predict_people else np.zeros_like(hv)])
        return static._replace(circles=circles, circle_vel=vel)

    def filter(self, t: float, odom, cmd: tuple, prev: tuple) -> tuple[float, float, float]:
        """The command to send instead of ``cmd`` (robot frame), given the pose in ``odom``."""
        out, scale, _ = safe_command(odom.xy, odom.yaw, cmd, prev, self.obstacles(t), self.scenario.robot.radius,
                                     self.limits, self.dt, margin=self.margin)
        if scale != 1.0:
            self.interventions += 1
            self.unsafe += int(scale < 0)
        return float(out[0]), float(out[1]), float(out[2])
