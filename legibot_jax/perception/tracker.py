"""Multi-person tracking in the world frame: constant-velocity Kalman filters + Hungarian association.

Each track is a 4-state constant-velocity Kalman filter ``[x, y, vx, vy]`` (m, m/s) driven by
white acceleration noise. The filter is ours (about forty lines of numpy, batched over tracks)
rather than filterpy's: it has no extra dependency, and it keeps every track's state in one
array so that predicting and updating ten tracks is a handful of vectorised operations instead
of ten Python objects.

Association per frame:

1. Predict every track to the frame's stamp.
2. Cost of track *i* and detection *j*: the negative log-likelihood ``d² + log det S`` of the
   innovation (``d²`` the squared Mahalanobis distance, ``S`` its covariance). The ``log det S``
   term stops uncertain, coasting tracks from winning detections from well-tracked ones.
3. Gate: pairs with ``d² > gate_chi2`` or farther than ``gate_distance`` are impossible.
4. ``scipy.optimize.linear_sum_assignment``, first for confirmed tracks, then for tentative
   tracks with the detections left over.
5. Unmatched detections start tentative tracks. A tentative track is confirmed after
   ``birth_hits`` hits and then gets the next ID (IDs are never reused); it is dropped if it
   misses ``tentative_misses`` frames in a row before that. A confirmed track is deleted after
   ``death_misses`` consecutive misses; in between it coasts on its prediction. A track the
   sensor could not have seen (outside the camera's field of view, as the caller says) collects
   no misses — a seated diner the robot looks away from stays — but its velocity decays and it
   is dropped after ``out_of_view_timeout``.

Each track's head heading has its own scalar Kalman filter on the circle (random-walk model,
wrapped innovations), fed with each measurement's heading standard deviation: a far, noisy
head-pose estimate moves it little, a close one a lot. The head's offset from the body is
smoothed exponentially.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from legibot_jax.errors import InputError
from legibot_jax.geometry import wrap_angle
from legibot_jax.stack.messages import Humans

_INF = 1e9


@dataclass(frozen=True)
class TrackerParams:
    """Tracker tuning.

    Attributes:
        accel_sigma: White acceleration noise of the CV model, m/s².
        measurement_sigma: Position noise of a confidence-1 detection, m (σ / √confidence otherwise).
        init_speed_sigma: Initial velocity uncertainty of a new track, m/s.
        gate_chi2: Mahalanobis gate (χ², 2 dof; 13.8 = 99.9 %).
        gate_distance: Euclidean gate, m.
        birth_hits: Hits that confirm a track (k).
        death_misses: Consecutive misses that delete a confirmed track (m).
        tentative_misses: Consecutive misses that drop a tentative track.
        heading_rate_sigma: Random-walk noise of the head heading, rad/√s.
        default_heading_sigma: Heading noise assumed when a measurement gives none, rad.
        heading_gate: Heading innovations beyond ``max(3σ, heading_gate)`` are rejected, rad.
        max_speed: Velocities are clipped to this, m/s.
        out_of_view_timeout: A confirmed track outside the sensor's view (see ``in_view`` in
            :meth:`Tracker.step`) collects no misses; it is deleted after this long unseen, s.
        out_of_view_damping: Time constant with which an unseen track's velocity decays, s.
    """

    accel_sigma: float = 1.0
    measurement_sigma: float = 0.08
    init_speed_sigma: float = 1.0
    gate_chi2: float = 13.8
    gate_distance: float = 1.5
    birth_hits: int = 3
    death_misses: int = 10
    tentative_misses: int = 2
    heading_rate_sigma: float = 0.8
    default_heading_sigma: float = 0.3
    heading_gate: float = 1.05
    max_speed: float = 3.0
    out_of_view_timeout: float = 30.0
    out_of_view_damping: float = 0.3


@dataclass(frozen=True)
class TrackSnapshot:
    """One track, for inspection. Shapes as in :class:`~legibot_jax.stack.messages.Humans`."""

    id: int
    xy: np.ndarray
    vel: np.ndarray
    cov: np.ndarray
    heading: float
    head_xy: np.ndarray
    confidence: float
    hits: int
    misses: int
    confirmed: bool


class Tracker:
    """Multi-person tracker (see the module docstring).

    Args:
        params: :class:`TrackerParams`.
    """

    def __init__(self, params: TrackerParams = TrackerParams()):
        if params.birth_hits < 1 or params.death_misses < 1:
            raise InputError("tracker", "birth_hits ≥ 1 and death_misses ≥ 1", (params.birth_hits, params.death_misses))
        self.params = params
        self.stamp: float | None = None
        self._last_step: float | None = None
        self._next_id = 0
        self.x = np.zeros((0, 4))  # states
        self.P = np.zeros((0, 4, 4))  # covariances
        self.ids = np.zeros(0, np.int64)  # -1 while tentative
        self.hits = np.zeros(0, np.int64)
        self.misses = np.zeros(0, np.int64)
        self.conf = np.zeros(0)
        self.heading = np.zeros(0)  # NaN unknown
        self.heading_var = np.zeros(0)
        self.head_off = np.zeros((0, 2))  # head centre − body position
        self.head_z = np.zeros(0)
        self.last_seen = np.zeros(0)

    # ---- bookkeeping -------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.x)

    @property
    def confirmed(self) -> np.ndarray:
        return self.ids >= 0

    def _keep(self, m: np.ndarray) -> None:
        for f in ("x", "P", "ids", "hits", "misses", "conf", "heading", "heading_var", "head_off", "head_z",
                  "last_seen"):
            setattr(self, f, getattr(self, f)[m])

    def reset(self) -> None:
        self.__init__(self.params)

    # ---- Kalman filter -----------------------------------------------------------------------
    def predict(self, stamp: float) -> None:
        """Propagate all tracks to ``stamp`` (s) with the constant-velocity model."""
        dt = 0.0 if self.stamp is None else float(stamp) - self.stamp
        if dt < 0:
            raise InputError("stamp", f"a time ≥ the last frame's ({self.stamp})", stamp)
        self.stamp = float(stamp)
        if dt == 0 or not len(self):
            return
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        q = self.params.accel_sigma ** 2
        Q = np.zeros((4, 4))
        Q[[0, 1], [0, 1]] = q * dt ** 4 / 4
        Q[[0, 1, 2, 3], [2, 3, 0, 1]] = q * dt ** 3 / 2
        Q[[2, 3], [2, 3]] = q * dt ** 2
        self.x = self.x @ F.T
        self.P = F @ self.P @ F.T + Q
        self.heading_var = self.heading_var + self.params.heading_rate_sigma ** 2 * dt

    def _R(self, conf: np.ndarray) -> np.ndarray:
        s2 = self.params.measurement_sigma ** 2 / np.clip(conf, 0.05, 1.0)
        return s2[:, None, None] * np.eye(2)[None]

    def _costs(self, tracks: np.ndarray, z: np.ndarray, R: np.ndarray) -> np.ndarray:
        """``(T, D)`` association cost ``d² + log det S`` (``_INF`` outside the gates)."""
        if len(tracks) == 0 or len(z) == 0:
            return np.zeros((len(tracks), len(z)))
        Pp = self.P[tracks][:, None, :2, :2]  # (T, 1, 2, 2)
        S = Pp + R[None]  # (T, D, 2, 2)
        y = z[None] - self.x[tracks][:, None, :2]  # (T, D, 2)
        a, b, c = S[..., 0, 0], S[..., 0, 1], S[..., 1, 1]
        det = a * c - b * b
        d2 = (c * y[..., 0] ** 2 - 2 * b * y[..., 0] * y[..., 1] + a * y[..., 1] ** 2) / det
        cost = d2 + np.log(det)
        far = (d2 > self.params.gate_chi2) | (np.linalg.norm(y, axis=-1) > self.params.gate_distance)
        return np.where(far, _INF, cost)

    def _update(self, ti: np.ndarray, z: np.ndarray, R: np.ndarray) -> None:
        if len(ti) == 0:
            return
        P = self.P[ti]
        S = P[:, :2, :2] + R
        Kg = P[:, :, :2] @ np.linalg.inv(S)  # (M, 4, 2)
        y = z - self.x[ti, :2]
        self.x[ti] = self.x[ti] + np.einsum("mij,mj->mi", Kg, y)
        IKH = np.eye(4)[None].repeat(len(ti), 0)
        IKH[:, :, :2] -= Kg
        self.P[ti] = IKH @ P @ IKH.transpose(0, 2, 1) + Kg @ R @ Kg.transpose(0, 2, 1)  # Joseph form
        sp = np.linalg.norm(self.x[ti, 2:], axis=1)
        scale = np.minimum(1.0, self.params.max_speed / np.maximum(sp, 1e-9))
        self.x[ti, 2:] *= scale[:, None]

    # ---- one frame ---------------------------------------------------------------------------
    def step(self, stamp: float, xy: np.ndarray, confidence: np.ndarray | None = None,
             heading: np.ndarray | None = None, heading_sigma: np.ndarray | None = None,
             head_xy: np.ndarray | None = None, head_z: np.ndarray | None = None,
             in_view: np.ndarray | None = None) -> np.ndarray:
        """Predict to ``stamp``, associate the detections, update, birth and delete tracks.

        Args:
            stamp: Frame time, s (non-decreasing).
            xy: ``(D, 2)`` measured positions, world, m.
            confidence: ``(D,)`` in (0, 1] (default 1).
            heading: ``(D,)`` head headings, rad (NaN unknown).
            heading_sigma: ``(D,)`` heading standard deviations, rad (default
                ``params.default_heading_sigma``).
            head_xy: ``(D, 2)`` head centres (NaN unknown).
            head_z: ``(D,)`` head heights.
            in_view: ``(T,)`` bool per current track (in :attr:`ids` order, after predicting to
                ``stamp``): whether the sensor could see it. Unmatched tracks out of view collect no
                misses (their velocity decays); None means all in view.

        Returns:
            ``(D,)`` the track ID each detection was assigned to (-1 for tentative or none).
        """
        p = self.params
        z = np.asarray(xy, float).reshape(-1, 2)
        d = len(z)
        conf = np.ones(d) if confidence is None else np.asarray(confidence, float).reshape(d)
        hd = np.full(d, np.nan) if heading is None else np.asarray(heading, float).reshape(d)
        hs = (np.full(d, p.default_heading_sigma) if heading_sigma is None
              else np.asarray(heading_sigma, float).reshape(d))
        hxy = np.full((d, 2), np.nan) if head_xy is None else np.asarray(head_xy, float).reshape(d, 2)
        hz = np.full(d, np.nan) if head_z is None else np.asarray(head_z, float).reshape(d)
        ok = np.all(np.isfinite(z), axis=1)
        self.predict(stamp)
        step_dt = 0.0 if self._last_step is None else self.stamp - self._last_step
        self._last_step = self.stamp
        R = self._R(conf)

        det_track = np.full(d, -1, np.int64)
        free_det = ok.copy()
        for stage in (self.confirmed, ~self.confirmed):
            tr = np.flatnonzero(stage)
            dj = np.flatnonzero(free_det)
            if len(tr) == 0 or len(dj) == 0:
                continue
            C = self._costs(tr, z[dj], R[dj])
            rows, cols = linear_sum_assignment(C)
            good = C[rows, cols] < _INF
            det_track[dj[cols[good]]] = tr[rows[good]]
            free_det[dj[cols[good]]] = False

        matched = det_track >= 0
        ti, dj = det_track[matched], np.flatnonzero(matched)
        self._update(ti, z[dj], R[dj])
        self.hits[ti] += 1
        self.misses[ti] = 0
        self.conf[ti] = 0.7 * self.conf[ti] + 0.3 * conf[dj]
        self._update_head(ti, dj, hd, hs, hxy, hz)
        self.last_seen[ti] = self.stamp
        missed = np.ones(len(self), bool)
        missed[ti] = False
        if in_view is not None:
            unseen = missed & ~np.asarray(in_view, bool).reshape(len(self)) & (self.ids >= 0)
            missed &= ~unseen
            if unseen.any() and step_dt > 0:
                self.x[unseen, 2:] *= np.exp(-step_dt / p.out_of_view_damping)
        self.misses[missed] += 1

        # Births.
        nb = np.flatnonzero(free_det)
        if len(nb):
            x0 = np.zeros((len(nb), 4))
            x0[:, :2] = z[nb]
            P0 = np.zeros((len(nb), 4, 4))
            P0[:, :2, :2] = R[nb]
            P0[:, 2, 2] = P0[:, 3, 3] = p.init_speed_sigma ** 2
            self.x = np.concatenate([self.x, x0])
            self.P = np.concatenate([self.P, P0])
            self.ids = np.concatenate([self.ids, -np.ones(len(nb), np.int64)])
            self.hits = np.concatenate([self.hits, np.ones(len(nb), np.int64)])
            self.misses = np.concatenate([self.misses, np.zeros(len(nb), np.int64)])
            self.conf = np.concatenate([self.conf, conf[nb]])
            self.heading = np.concatenate([self.heading, hd[nb]])
            self.heading_var = np.concatenate([self.heading_var, np.where(np.isfinite(hs[nb]), hs[nb], 1.0) ** 2])
            off = np.where(np.isfinite(hxy[nb]), hxy[nb] - z[nb], 0.0)
            self.head_off = np.concatenate([self.head_off, off])
            self.head_z = np.concatenate([self.head_z, hz[nb]])
            self.last_seen = np.concatenate([self.last_seen, np.full(len(nb), self.stamp)])
            det_track[nb] = np.arange(len(self) - len(nb), len(self))

        # Confirmations (IDs in order of track creation, never reused).
        new = (self.ids < 0) & (self.hits >= p.birth_hits)
        for i in np.flatnonzero(new):
            self.ids[i] = self._next_id
            self._next_id += 1

        # Deaths.
        dead = np.where(self.ids >= 0, self.misses >= p.death_misses, self.misses >= p.tentative_misses)
        dead |= (self.stamp - self.last_seen) > p.out_of_view_timeout
        out = np.where(det_track >= 0, self.ids[np.maximum(det_track, 0)] if len(self) else -1, -1)
        self._keep(~dead)
        return out

    def _update_head(self, ti, dj, hd, hs, hxy, hz) -> None:
        if len(ti) == 0:
            return
        z = hd[dj]
        r = np.where(np.isfinite(hs[dj]), hs[dj], self.params.default_heading_sigma) ** 2
        have = np.isfinite(z)
        old = self.heading[ti]
        known = np.isfinite(old)
        pv = self.heading_var[ti]
        gain = np.where(known, pv / (pv + r), 1.0)
        innov = np.where(known, wrap_angle(np.nan_to_num(z) - np.nan_to_num(old)), 0.0)
        # Outlier gate (a mirrored head-pose fit): a big jump waits until the track's own heading
        # uncertainty has grown (a real head turn gets through within a few frames).
        gate = np.maximum(3.0 * np.sqrt(pv + r), self.params.heading_gate)
        have &= ~known | (np.abs(innov) <= gate)
        new = np.where(known, np.nan_to_num(old) + gain * innov, z)
        new = wrap_angle(new)
        self.heading[ti] = np.where(have, new, old)
        self.heading_var[ti] = np.where(have, np.where(known, (1 - gain) * pv, r), pv)
        off_new = hxy[dj] - self.x[ti, :2]
        okh = np.all(np.isfinite(off_new), axis=1) & (np.linalg.norm(np.nan_to_num(off_new), axis=1) <= 0.6)
        self.head_off[ti] = np.where(okh[:, None], 0.5 * self.head_off[ti] + 0.5 * off_new, self.head_off[ti])
        zn = hz[dj]
        self.head_z[ti] = np.where(np.isfinite(zn), np.where(np.isfinite(self.head_z[ti]),
                                                             0.5 * self.head_z[ti] + 0.5 * zn, zn), self.head_z[ti])

    # ---- outputs -----------------------------------------------------------------------------
    def humans(self, stamp: float | None = None) -> Humans:
        """The confirmed tracks as a :class:`Humans` message (coasting tracks included)."""
        m = self.confirmed
        order = np.argsort(self.ids[m], kind="stable")
        conf = (self.conf * 0.85 ** self.misses)[m][order]
        return Humans(stamp=float(self.stamp if stamp is None else stamp), ids=self.ids[m][order].copy(),
                      xy=self.x[m, :2][order].copy(), vel=self.x[m, 2:][order].copy(),
                      heading=self.heading[m][order].copy(), confidence=np.clip(conf, 0.0, 1.0))

    def head_xy(self) -> np.ndarray:
        """``(T, 2)`` head centres of all tracks (body position + smoothed offset)."""
        return self.x[:, :2] + self.head_off

    def snapshot(self) -> list[TrackSnapshot]:
        """All tracks, tentative included."""
        hx = self.head_xy()
        return [TrackSnapshot(int(self.ids[i]), self.x[i, :2].copy(), self.x[i, 2:].copy(), self.P[i].copy(),
                              float(self.heading[i]), hx[i].copy(), float(self.conf[i]), int(self.hits[i]),
                              int(self.misses[i]), bool(self.ids[i] >= 0)) for i in range(len(self))]

    def index_of(self, track_id: int) -> int:
        """Row of the confirmed track ``track_id``, or -1."""
        hit = np.flatnonzero(self.ids == int(track_id))
        return int(hit[0]) if len(hit) else -1
