"""The paper's legibility score L (Eq. 11), hard and soft, and Dragan's legibility integral."""

import numpy as np
import pytest

from legibot_jax.errors import InputError
from legibot_jax.evaluation import (correctness, dragan_legibility, eq11_score, goal_posterior, legibility_score,
                                    partial_beliefs, partial_end_indices)
from legibot_jax.evaluation.handmade import polyline_trajectory
from legibot_jax.scenario import parse_scenario

H3 = 1 + 1 / 2 + 1 / 3


def scene(goals, target=0, observer_xy=(0.0, 0.0), heading_deg=90.0, fov_deg=360.0):
    return parse_scenario({
        "name": "eq11",
        "robot": {"xy": [0.0, 0.0], "arrive_distance": 0.3},
        "goals": [{"name": f"G{i}", "xy": list(g), "target": i == target} for i, g in enumerate(goals)],
        "observers": [{"name": "O", "xy": list(observer_xy), "heading_deg": heading_deg, "fov_deg": fov_deg,
                       "target": True}],
    })


def test_eq11_known_values():
    assert eq11_score([1, 1, 1]) == 1.0
    assert eq11_score([1, 1, 0]) == pytest.approx((1 + 1 / 2) / H3)
    assert eq11_score([0, 0, 1]) == pytest.approx((1 / 3) / H3)
    assert eq11_score([0, 0, 0]) == 0.0
    assert eq11_score([0.5, 0.5, 0.5]) == pytest.approx(0.5)


@pytest.mark.parametrize("bad", [[1, 1], [1, 1, 1, 1], [1.2, 0, 0], [-0.1, 0, 0], [np.nan, 0, 0]])
def test_eq11_rejects_bad_correctness(bad):
    with pytest.raises(InputError):
        eq11_score(bad)


def test_partials_end_at_25_50_75_percent():
    traj = polyline_trajectory([[0, 0], [4.0, 0]], speed=1.0, dt=0.1)   # 4 s, samples every 0.1 s
    idx = partial_end_indices(traj)
    np.testing.assert_allclose(traj[idx, 0], [1.0, 2.0, 3.0], atol=1e-9)


def test_L_is_1_when_every_partial_is_correct():
    scn = scene([(5.0, 2.0), (5.0, -2.0)])
    traj = polyline_trajectory([[0, 0], [4.6, 1.84]])                   # straight for the target G0
    b = partial_beliefs(scn, traj)
    assert np.all(b[:, 0] - b[:, 1] >= 0.1)
    assert legibility_score(scn, traj, mode="hard") == 1.0
    assert 0.5 < legibility_score(scn, traj, mode="soft") < 1.0


def test_L_when_only_the_first_two_partials_are_correct():
    # Up toward the target (0, 4) for 2 m, then down past the start toward the other goal (0, -4).
    scn = scene([(0.0, 4.0), (0.0, -4.0)], observer_xy=(3.0, 0.0), heading_deg=180.0, fov_deg=180.0)
    traj = polyline_trajectory([[0, 0], [0, 2.0], [0, -2.5]])
    ans = correctness(partial_beliefs(scn, traj), scn.target_index, "hard", 0.1)
    np.testing.assert_array_equal(ans, [1.0, 1.0, 0.0])
    assert legibility_score(scn, traj, mode="hard") == pytest.approx((1 + 1 / 2) / H3)


def test_soft_L_uses_the_target_probability_at_each_partial_end():
    scn = scene([(0.0, 4.0), (0.0, -4.0)], observer_xy=(3.0, 0.0), heading_deg=180.0, fov_deg=180.0)
    traj = polyline_trajectory([[0, 0], [0, 2.0], [0, -2.5]])
    post = goal_posterior(scn, traj)
    p = post[partial_end_indices(traj), 0]
    assert legibility_score(scn, traj, mode="soft") == pytest.approx(float(np.dot([1, 1 / 2, 1 / 3], p) / H3))


def test_not_sure_counts_zero():
    scn = scene([(5.0, 2.0), (5.0, -2.0)])
    bisector = polyline_trajectory([[0, 0], [4.0, 0]])
    assert legibility_score(scn, bisector, mode="hard") == 0.0
    assert legibility_score(scn, bisector, mode="soft") == pytest.approx(0.5)
    # a small lead: right answer by arg-max but below the margin
    b = np.array([[0.54, 0.46], [0.56, 0.44], [0.70, 0.30]])
    np.testing.assert_array_equal(correctness(b, 0, "hard", 0.1), [0.0, 1.0, 1.0])
    np.testing.assert_array_equal(correctness(b, 0, "hard", 0.0), [1.0, 1.0, 1.0])
    with pytest.raises(InputError, match="mode"):
        correctness(b, 0, "medium")


def test_dragan_legibility():
    scn = scene([(5.0, 2.0), (5.0, -2.0)])
    assert dragan_legibility(scn, polyline_trajectory([[0, 0], [4.0, 0]])) == pytest.approx(0.5)
    to_target = dragan_legibility(scn, polyline_trajectory([[0, 0], [4.6, 1.84]]))
    to_other = dragan_legibility(scn, polyline_trajectory([[0, 0], [4.6, -1.84]]))
    assert to_target > 0.5 > to_other
    assert to_target == pytest.approx(1.0 - to_other)                   # mirror symmetry
    # f(t) = T - t rewards early disambiguation: reveal first, then go straight, beats the reverse
    early = dragan_legibility(scn, polyline_trajectory([[0, 0], [2.0, 1.5], [4.6, 1.84]]))
    late = dragan_legibility(scn, polyline_trajectory([[0, 0], [2.6, 0.34], [4.6, 1.84]]))
    assert early > late
