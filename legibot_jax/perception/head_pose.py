"""Head position and heading from face keypoints plus depth, with a shoulder-line fallback.

**Face model.** The face keypoints sit at known offsets from the head centre in a head frame
(x forward, y the person's left, z up): the nose 0.10 m ahead, the eyes 0.075 m ahead and
±0.032 m to the sides, the ears ±0.095 m to the sides. The horizontal *bearing* of each keypoint
seen from the camera depends only on its pixel (not on depth), and on the head's relative yaw α
(α = 0 when the person faces the camera): the nose's bearing against the ear midpoint's, scaled
by the head's range, is ``≈ 0.10 sin α / ρ``; the signed ear separation (left ear on the image's
right when facing the camera) is ``≈ 0.19 cos α / ρ``. The estimator grid-searches α over the
full circle, fitting the bearings of the visible face keypoints by least squares, plus a
visibility term: a visible nose or eye means the face is turned towards the camera, a missing
one (that the model says should be visible) the opposite. The head's range ρ comes from the
median depth of the face keypoints, corrected by their modelled depth offsets.

**Fallback.** With fewer than two face keypoints, the heading is the normal of the shoulder
line (from the shoulders' depth; the hip line if a shoulder is missing), its sign resolved by
face visibility: towards the camera when
a nose or eye is visible, away otherwise (left/right labels are unreliable seen from behind).
Seen from behind (ears only) the face fit has two mirror solutions; the shoulder heading, as
a weak prior, picks one.

Angles are radians, world frame, counter-clockwise from +x.
"""

from __future__ import annotations

import functools

import numpy as np

from legibot_jax.geometry import wrap_angle
from legibot_jax.perception import keypoints as K

#: Face keypoint offsets from the head centre in the head frame (forward, left), m.
FACE_OFFSETS = np.array([
    [0.100, 0.0],  # nose
    [0.075, 0.032],  # left eye
    [0.075, -0.032],  # right eye
    [-0.010, 0.095],  # left ear
    [-0.010, -0.095],  # right ear
])
#: Face keypoint heights above the head centre, m.
FACE_HEIGHTS = np.array([-0.02, 0.03, 0.03, 0.0, 0.0])
#: Outward surface normals of the face keypoints in the head frame (forward, left).
FACE_NORMALS = np.array([
    [1.0, 0.0],
    [np.cos(np.radians(30)), np.sin(np.radians(30))],
    [np.cos(np.radians(30)), -np.sin(np.radians(30))],
    [0.0, 1.0],
    [0.0, -1.0],
])
#: A face keypoint is modelled visible when ``normal · (direction to camera) > threshold``.
FACE_VISIBLE_COS = np.array([-0.3, -0.4, -0.4, -0.6, -0.6])


def masked_median(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Median over the last axis of ``values`` where ``mask`` (and finite); NaN where none."""
    v = np.where(mask & np.isfinite(values), values, np.inf)
    v = np.sort(v, axis=-1)
    k = np.sum(np.isfinite(v), axis=-1)
    lo = np.take_along_axis(v, np.maximum((k - 1) // 2, 0)[..., None], -1)[..., 0]
    hi = np.take_along_axis(v, np.minimum(np.maximum(k // 2, 0), v.shape[-1] - 1)[..., None], -1)[..., 0]
    with np.errstate(invalid="ignore"):
        return np.where(k > 0, 0.5 * (lo + hi), np.nan)


@functools.lru_cache(maxsize=4)
def _face_model(grid: int):
    """Per candidate relative yaw α (``grid`` of them): the face keypoints' offsets along
    (``dep``, away from the camera) and across (``lat``, to the left) the viewing direction,
    ``(1, A, 5)``, and the visibility penalties ``(A, 5)`` for seen and for missing keypoints."""
    alphas = np.linspace(-np.pi, np.pi, grid, endpoint=False)
    ca, sa = np.cos(alphas)[:, None], np.sin(alphas)[:, None]
    ox, oy = FACE_OFFSETS[:, 0][None], FACE_OFFSETS[:, 1][None]
    dep = -ox * ca + oy * sa
    lat = -ox * sa - oy * ca
    facing = FACE_NORMALS[:, 0][None] * ca - FACE_NORMALS[:, 1][None] * sa  # normal · direction to camera
    thr = FACE_VISIBLE_COS[None]
    pen_vis = np.maximum(thr - facing, 0.0) ** 2  # seen although facing away
    pen_miss = np.maximum(facing - thr - 0.4, 0.0) ** 2  # missing although clearly facing the camera
    for a in (alphas, dep, lat, pen_vis, pen_miss):
        a.setflags(write=False)
    return alphas, dep[None], lat[None], pen_vis, pen_miss


def fit_face_heading(bearing: np.ndarray, face_valid: np.ndarray, face_range: np.ndarray,
                     rho0: np.ndarray, sigma: np.ndarray, *, head_depth: float = 0.06,
                     prior: np.ndarray | None = None, prior_weight: float = 4.0, grid: int = 180,
                     vis_weight: float = 3.0, miss_weight: float = 1.0):
    """Fit the relative head yaw from face-keypoint bearings and depths (vectorised over people).

    The head centre's range ρ is the median range of the face keypoints' depth points plus
    ``head_depth``. For every candidate relative yaw α on a grid, the centre's bearing is the mean
    of the measured bearings minus the modelled ones; the cost is the χ² of the bearing residuals
    (σ = ``sigma``) plus visibility penalties and the optional heading prior.

    Args:
        bearing: ``(N, 5)`` world bearing of each face keypoint from the camera centre, rad.
        face_valid: ``(N, 5)`` bool, keypoint detected.
        face_range: ``(N, 5)`` horizontal range of each keypoint's depth point, m (NaN without depth).
        rho0: ``(N,)`` fallback head range, m (used where no face keypoint has depth).
        sigma: ``(N,)`` bearing noise, rad.
        head_depth: Depth from the visible face surface to the head centre, m.
        prior: ``(N,)`` optional heading prior, rad (NaN for none), added as
            ``prior_weight · (1 − cos(heading − prior))``; it picks between the mirror solutions
            that ears alone leave.
        prior_weight: Its weight.
        grid: Number of candidate α over 2π.
        vis_weight, miss_weight: Weights of the visibility terms (in units of the χ² cost).

    Returns:
        ``(heading (N,), centre_bearing (N,), rho (N,), cost (N,))``; heading NaN where fewer than
        two face keypoints are valid.
    """
    n = len(bearing)
    if n == 0:
        z = np.zeros(0)
        return z, z, z, z
    valid = face_valid.astype(bool)
    nvalid = valid.sum(1)
    first = np.argmax(valid, axis=1)
    beta_ref = bearing[np.arange(n), first]
    x = np.where(valid, wrap_angle(bearing - beta_ref[:, None]), 0.0)  # (N, 5) bearing relative to ref
    alphas, dep, lat, pen_vis, pen_miss = _face_model(grid)
    cost = vis_weight * (valid.astype(float) @ pen_vis.T) + miss_weight * ((~valid).astype(float) @ pen_miss.T)
    # Range of the head centre: the depth sampled at a face keypoint is the round head's front
    # surface there, a few cm before the centre (on a round head depth says little about yaw).
    has_r = valid & np.isfinite(face_range)
    rho = masked_median(face_range, has_r) + head_depth
    rho = np.where(np.isfinite(rho), rho, rho0)[:, None]  # (N, 1)
    # Bearings.
    delta = np.arctan2(lat, rho[..., None] + dep)  # (N, A, 5)
    w = valid[:, None, :]
    resid = np.where(w, x[:, None, :] - delta, 0.0)
    mean = resid.sum(-1) / np.maximum(nvalid, 1)[:, None]
    r = np.where(w, resid - mean[..., None], 0.0)
    cost += (r ** 2).sum(-1) / sigma[:, None] ** 2
    if prior is not None:
        phi = beta_ref[:, None] + mean + np.pi + alphas[None]  # (N, A) heading of each candidate
        pw = np.asarray(prior_weight, float).reshape(-1, 1) if np.ndim(prior_weight) else prior_weight
        pr = pw * (1.0 - np.cos(phi - np.nan_to_num(prior)[:, None]))
        cost = cost + np.where(np.isfinite(prior)[:, None], pr, 0.0)
    best = np.argmin(cost, axis=1)
    rows = np.arange(n)
    # Parabolic refinement around the grid minimum.
    c0 = cost[rows, best]
    cm = cost[rows, (best - 1) % grid]
    cp = cost[rows, (best + 1) % grid]
    den = cm - 2 * c0 + cp
    frac = np.where(den > 1e-12, 0.5 * (cm - cp) / np.where(den > 1e-12, den, 1.0), 0.0)
    step = 2 * np.pi / grid
    alpha = alphas[best] + np.clip(frac, -0.5, 0.5) * step
    centre = beta_ref + mean[rows, best]
    heading = wrap_angle(centre + np.pi + alpha)
    heading = np.where(nvalid >= 2, heading, np.nan)
    return heading, centre, rho[:, 0], c0


def shoulder_heading(p_left: np.ndarray, p_right: np.ndarray, to_camera: np.ndarray,
                     face_visible: np.ndarray, min_width: float = 0.12, label_zone: float = 0.25) -> np.ndarray:
    """Heading from the shoulder-line normal, the facing sign resolved by face visibility.

    Args:
        p_left, p_right: ``(N, 2)`` world xy of the left and right shoulders (NaN if unknown).
        to_camera: ``(N, 2)`` unit vectors from the person towards the camera.
        face_visible: ``(N,)`` bool, a nose or eye was detected.
        min_width: Shorter shoulder lines (m) give no heading.
        label_zone: Where ``|normal · to_camera| < label_zone`` (near profile) the left/right labels
            decide the sign instead of visibility.

    Returns:
        ``(N,)`` heading, rad (NaN where unknown).
    """
    d = p_left - p_right
    nrm = np.stack([d[:, 1], -d[:, 0]], axis=1)  # rotate (left − right) by −90°: forward if labels are right
    width = np.linalg.norm(d, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        nrm = nrm / width[:, None]
    dot = np.sum(nrm * to_camera, axis=1)
    flip = (np.abs(dot) >= label_zone) & ((dot > 0) != face_visible)
    nrm = np.where(flip[:, None], -nrm, nrm)
    h = np.arctan2(nrm[:, 1], nrm[:, 0])
    return np.where(np.isfinite(width) & (width >= min_width), h, np.nan)


def estimate_head_pose(uv_valid: np.ndarray, points: np.ndarray, rays_world: np.ndarray, cam_xy: np.ndarray,
                       confidence: np.ndarray, body_xy: np.ndarray, pixel_sigma: float, focal: float,
                       weak_prior: float = 1.0, max_head_offset: float = 0.5):
    """Head position and heading for N people.

    Args:
        uv_valid: ``(N, 17)`` bool, keypoint detected.
        points: ``(N, 17, 3)`` world joint points from depth (NaN without depth).
        rays_world: ``(N, 17, 3)`` world directions of the keypoint rays.
        cam_xy: ``(2,)`` camera centre, world.
        confidence: ``(N, 17)`` keypoint confidences.
        body_xy: ``(N, 2)`` body position (fallback range and head position), NaN if unknown.
        pixel_sigma: Keypoint pixel noise, px.
        focal: Focal length, px.
        weak_prior: Weight of the body-line heading prior when the face is in view.
        max_head_offset: Face depth points farther than this from the body's range are ignored, m.

    Returns:
        dict with ``heading (N,)``, ``head_xy (N, 2)``, ``head_z (N,)``, ``heading_confidence (N,)``,
        ``heading_sigma (N,)`` (rad, the heading's standard deviation), ``method (N,)`` (0 face,
        1 shoulders, -1 none).
    """
    n = len(uv_valid)
    face = np.array(K.FACE)
    fvalid = uv_valid[:, face]
    bearing = np.arctan2(rays_world[:, face, 1], rays_world[:, face, 0])
    fp = points[:, face, :2] - cam_xy
    frange = np.linalg.norm(fp, axis=-1)
    body_range = np.linalg.norm(body_xy - cam_xy, axis=1)
    rho0 = np.where(np.isfinite(body_range), body_range, 3.0)
    # Face depths that hit the background (ears sit on the head's silhouette; small far heads):
    # drop those inconsistent with the body's range, and prefer the nose and eyes to the ears.
    frange = np.where(np.isfinite(body_range)[:, None] & (np.abs(frange - body_range[:, None]) > max_head_offset),
                      np.nan, frange)
    inner = np.isfinite(frange[:, :3]).any(1)
    frange[:, 3:] = np.where(inner[:, None], np.nan, frange[:, 3:])
    sigma = np.hypot(pixel_sigma / focal, 0.012 / np.maximum(rho0, 0.5))
    # Shoulder-line heading (sign from face visibility): the fallback, and the prior that
    # resolves the mirror ambiguity of a face seen from behind (ears only).
    pl = points[:, K.LEFT_SHOULDER, :2]
    pr = points[:, K.RIGHT_SHOULDER, :2]
    mid = 0.5 * (pl + pr)
    to_cam = cam_xy - mid
    with np.errstate(invalid="ignore", divide="ignore"):
        to_cam = to_cam / np.linalg.norm(to_cam, axis=1, keepdims=True)
    face_vis = uv_valid[:, [K.NOSE, K.LEFT_EYE, K.RIGHT_EYE]].any(1)
    hs = shoulder_heading(pl, pr, to_cam, face_vis)
    # The hip line is the same cue lower down, for when a shoulder is hidden.
    hl, hr = points[:, K.LEFT_HIP, :2], points[:, K.RIGHT_HIP, :2]
    hmid = 0.5 * (hl + hr)
    to_cam_h = cam_xy - hmid
    with np.errstate(invalid="ignore", divide="ignore"):
        to_cam_h = to_cam_h / np.linalg.norm(to_cam_h, axis=1, keepdims=True)
    hs = np.where(np.isfinite(hs), hs, shoulder_heading(hl, hr, to_cam_h, face_vis))
    # Seen from behind the body line is the only cue for the mirror ambiguity (strong prior); with a
    # face in view it only breaks near-ties (weak prior: heads turn relative to bodies).
    prior = hs
    prior_weight = np.where(face_vis, weak_prior, 4.0)
    heading, centre, rho, _ = fit_face_heading(bearing, fvalid, frange, rho0, sigma, prior=prior,
                                               prior_weight=prior_weight)
    head_xy = cam_xy + rho[:, None] * np.stack([np.cos(centre), np.sin(centre)], axis=1)
    nf = fvalid.sum(1)
    conf_face = np.where(fvalid, confidence[:, face], 0.0).sum(1) / np.maximum(nf, 1) * np.minimum(nf / 3.0, 1.0)
    head_z = masked_median(points[:, face, 2], fvalid)
    method = np.where(np.isfinite(heading), 0, -1)
    head_xy = np.where(np.isfinite(heading)[:, None], head_xy, np.nan)

    # Shoulder fallback.
    use = ~np.isfinite(heading) & np.isfinite(hs)
    heading = np.where(use, hs, heading)
    method = np.where(use, 1, method)
    sconf = 0.5 * 0.5 * (confidence[:, K.LEFT_SHOULDER] + confidence[:, K.RIGHT_SHOULDER])
    conf_face = np.where(use, sconf, conf_face)
    fallback_xy = np.where(np.isfinite(mid), mid, body_xy)
    head_xy = np.where(np.isnan(head_xy), fallback_xy, head_xy)
    sz = masked_median(points[:, [K.LEFT_SHOULDER, K.RIGHT_SHOULDER], 2], np.ones((n, 2), bool)) + 0.2
    head_z = np.where(np.isfinite(head_z), head_z, sz)
    conf = np.where(np.isfinite(heading), np.clip(conf_face, 0.0, 1.0), 0.0)
    # Heading noise: the bearing noise times the head's range over the nose's lever arm (face), or
    # a fixed 0.3 rad (shoulders); inflated for weak evidence.
    sig = np.where(method == 0, sigma * rho / 0.08, 0.3) / np.sqrt(np.maximum(conf, 0.05))
    sig = np.where(np.isfinite(heading), np.clip(sig, 0.03, 1.5), np.nan)
    return {"heading": heading, "head_xy": head_xy, "head_z": head_z, "heading_confidence": conf,
            "heading_sigma": sig, "method": method}
