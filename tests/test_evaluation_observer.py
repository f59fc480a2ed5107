"""The simulated observer: Bayesian goal inference (Dragan & Srinivasa) with FOV gating."""

import math

import numpy as np
import pytest

from legibot_jax.errors import InputError
from legibot_jax.evaluation import goal_posterior, in_field_of_view
from legibot_jax.evaluation.handmade import polyline_trajectory
from legibot_jax.scenario import parse_scenario


def two_goal_scene(observer=None, goals=((4.0, 2.0), (4.0, -2.0)), target=0, start=(0.0, 0.0)):
    """Two goals symmetric about the x axis; one observer at (5, 0) facing the robot, 180° FOV."""
    obs = observer or {"name": "O", "xy": [5.0, 0.0], "heading_deg": 180.0, "fov_deg": 180.0, "target": True}
    return parse_scenario({
        "name": "two-goals",
        "robot": {"xy": list(start), "arrive_distance": 0.5},
        "goals": [{"name": f"G{i}", "xy": list(g), "target": i == target} for i, g in enumerate(goals)],
        "observers": [obs],
    })


def test_bisector_path_is_undecided():
    scn = two_goal_scene()
    traj = polyline_trajectory([[0, 0], [3.5, 0]])
    for gating in (True, False):
        post = goal_posterior(scn, traj, fov_gating=gating)
        assert post.shape == (len(traj), 2)
        np.testing.assert_allclose(post, 0.5, atol=1e-12)


def test_belief_moves_toward_the_goal_being_approached():
    scn = two_goal_scene()
    traj = polyline_trajectory([[0, 0], [3.0, 1.5]])  # straight for G0 = (4, 2)
    post = goal_posterior(scn, traj, beta=1.0)
    np.testing.assert_allclose(post.sum(axis=1), 1.0)
    assert post[0, 0] == pytest.approx(0.5)
    assert np.all(np.diff(post[:, 0]) >= -1e-12)          # monotone toward G0
    assert post[-1, 0] > 0.75
    # the closed form at the end: P(G0) = 1 / (1 + exp(-β[(V1(Q) - V1(S)) - (V0(Q) - V0(S))]))
    q, s = traj[-1, 1:3], np.zeros(2)
    g0, g1 = np.array([4.0, 2.0]), np.array([4.0, -2.0])
    dv = (np.linalg.norm(q - g1) - np.linalg.norm(s - g1)) - (np.linalg.norm(q - g0) - np.linalg.norm(s - g0))
    assert post[-1, 0] == pytest.approx(1.0 / (1.0 + math.exp(-dv)), rel=1e-12)


def test_beta_sharpens_and_zero_beta_keeps_prior():
    scn = two_goal_scene()
    traj = polyline_trajectory([[0, 0], [3.0, 1.5]])
    p1 = goal_posterior(scn, traj, beta=1.0)[-1, 0]
    p3 = goal_posterior(scn, traj, beta=3.0)[-1, 0]
    assert p3 > p1 > 0.5
    np.testing.assert_allclose(goal_posterior(scn, traj, beta=0.0), 0.5)


def test_prior_is_the_initial_belief_and_tilts_the_posterior():
    scn = two_goal_scene()
    traj = polyline_trajectory([[0, 0], [3.5, 0]])
    post = goal_posterior(scn, traj, prior=[7.0, 3.0])       # normalised to 0.7 / 0.3
    np.testing.assert_allclose(post, np.tile([0.7, 0.3], (len(traj), 1)), atol=1e-12)


def test_fov_gating_freezes_the_belief_while_the_head_is_turned():
    # O* looks at the robot (180°), turns away (0°) during 2–4 s, and looks back at 4 s.
    obs = {"name": "O", "xy": [5.0, 0.0], "heading_deg": 180.0, "fov_deg": 120.0, "target": True,
           "heading_schedule": [[0.0, 180.0], [1.999, 180.0], [2.0, 0.0], [3.999, 0.0], [4.0, 180.0]]}
    scn = two_goal_scene(observer=obs)
    traj = polyline_trajectory([[0, 0], [3.0, 1.5]], speed=0.5, dt=0.1)
    gated = goal_posterior(scn, traj)
    free = goal_posterior(scn, traj, fov_gating=False)
    t = traj[:, 0]
    vis = in_field_of_view(scn, traj)
    assert vis[t < 1.95].all() and not vis[(t > 2.05) & (t < 3.95)].any() and vis[t > 4.05].all()
    last_seen = int(np.flatnonzero(t < 2.0)[-1])
    frozen = (t >= 2.0) & (t < 4.0)
    np.testing.assert_allclose(gated[frozen], np.tile(free[last_seen], (frozen.sum(), 1)))
    assert free[frozen][-1, 0] > gated[frozen][-1, 0] + 0.05    # the ungated belief kept moving
    np.testing.assert_allclose(gated[t >= 4.0], free[t >= 4.0])  # back in view: the whole path counts
    np.testing.assert_allclose(gated[t < 2.0], free[t < 2.0])


def test_belief_stays_at_prior_until_the_robot_enters_the_view():
    # O* at (5, 0) faces +x, away from the robot, with a 90° FOV: the robot is never seen.
    obs = {"name": "O", "xy": [5.0, 0.0], "heading_deg": 0.0, "fov_deg": 90.0, "target": True}
    scn = two_goal_scene(observer=obs)
    traj = polyline_trajectory([[0, 0], [3.0, 1.5]])
    assert not in_field_of_view(scn, traj).any()
    np.testing.assert_allclose(goal_posterior(scn, traj, prior=[0.6, 0.4]), np.tile([0.6, 0.4], (len(traj), 1)))


def test_spatial_fov_exit_holds_belief():
    # Narrow 60° FOV facing -x from (5, 0): the robot leaves the cone while climbing toward (4, 3.5).
    obs = {"name": "O", "xy": [5.0, 0.0], "heading_deg": 180.0, "fov_deg": 60.0, "target": True}
    scn = two_goal_scene(observer=obs, goals=((4.0, 3.5), (4.0, -3.5)))
    traj = polyline_trajectory([[0, 0], [1.0, 0.0], [3.5, 3.0]])
    vis = in_field_of_view(scn, traj)
    assert vis[0] and not vis[-1]
    gated = goal_posterior(scn, traj)
    k = int(np.flatnonzero(vis)[-1])
    np.testing.assert_allclose(gated[k:], np.tile(gated[k], (len(traj) - k, 1)))


@pytest.mark.parametrize("bad, field", [
    (np.zeros((5, 2)), "trajectory"),
    (np.array([[0, 0, 0, 0], [1.0, np.nan, 0, 0]]), "trajectory[1]"),
    (np.array([[1.0, 0, 0, 0], [0.5, 1, 0, 0]]), "trajectory[1][0]"),
])
def test_bad_trajectories_raise_input_error(bad, field):
    with pytest.raises(InputError) as e:
        goal_posterior(two_goal_scene(), bad)
    assert e.value.field == field


def test_bad_beta_prior_and_gating_without_observers():
    scn = two_goal_scene()
    traj = polyline_trajectory([[0, 0], [1, 0]])
    with pytest.raises(InputError, match="beta"):
        goal_posterior(scn, traj, beta=-1.0)
    with pytest.raises(InputError, match="prior"):
        goal_posterior(scn, traj, prior=[1.0, 0.0, 0.0])
    with pytest.raises(InputError, match="prior"):
        goal_posterior(scn, traj, prior=[0.0, 0.0])
    bare = parse_scenario({"name": "bare", "robot": {"xy": [0, 0]},
                           "goals": [{"xy": [4, 2], "target": True}, {"xy": [4, -2]}]})
    with pytest.raises(InputError, match="observers"):
        goal_posterior(bare, traj)
    assert goal_posterior(bare, traj, fov_gating=False).shape == (len(traj), 2)


from hypothesis import given, settings, strategies as st  # noqa: E402


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=2, max_size=8),
       st.floats(0.0, 5.0))
def test_posterior_is_a_distribution_and_mirror_symmetric(points, beta):
    scn = two_goal_scene()
    pts = np.array([[0.0, 0.0]] + [list(p) for p in points])
    if np.all(np.hypot(*np.diff(pts, axis=0).T) < 1e-6):
        pts[-1] += 1.0
    traj = polyline_trajectory(pts, speed=0.5, dt=0.2)
    post = goal_posterior(scn, traj, beta=beta, fov_gating=False)
    assert np.all((post >= 0) & (post <= 1))
    np.testing.assert_allclose(post.sum(axis=1), 1.0)
    mirrored = traj.copy()
    mirrored[:, 2] *= -1                                    # reflect y: the goals swap roles
    np.testing.assert_allclose(goal_posterior(scn, mirrored, beta=beta, fov_gating=False), post[:, ::-1],
                               atol=1e-12)
