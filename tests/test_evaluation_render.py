"""Study stimuli: the pinhole projection, a rendered frame, and the GIF videos."""

import json
import math

import numpy as np
import pytest
from PIL import Image

from legibot_jax.errors import InputError
from legibot_jax.evaluation import Camera, observer_camera, project_point, render_observer_view, render_study_stimuli
from legibot_jax.evaluation.render import COLOURS, ObserverView
from legibot_jax.evaluation.handmade import polyline_trajectory
from legibot_jax.scenario import parse_scenario


def scene():
    return parse_scenario({
        "name": "render",
        "robot": {"xy": [0.0, 0.0], "radius": 0.3},
        "goals": [{"name": "G0", "xy": [6.0, 1.0], "target": True}, {"name": "G1", "xy": [6.0, -1.0]}],
        "observers": [
            {"name": "O", "xy": [7.0, 1.0], "heading_deg": 180.0, "fov_deg": 120.0, "target": True},
            {"name": "P", "xy": [7.0, -1.0], "heading_deg": 180.0, "fov_deg": 120.0,
             "heading_schedule": [[0.0, 180.0], [1.0, 90.0]]},
        ],
        "obstacles": {"circles": [[6.0, 1.0, 0.4], [6.0, -1.0, 0.4], [7.0, 1.0, 0.25]],
                      "segments": [[-1.0, 3.0, 9.0, 3.0]]},
    })


def test_project_point_known_values():
    cam = Camera(np.array([0.0, 0.0, 1.2]), yaw=0.0, pitch=0.0, hfov=math.radians(90.0), width=320, height=240)
    assert cam.focal == pytest.approx(160.0)
    np.testing.assert_allclose(project_point(cam, [5.0, 0.0, 1.2]), [160.0, 120.0])     # straight ahead: centre
    np.testing.assert_allclose(project_point(cam, [2.0, -1.0, 1.2]), [240.0, 120.0])    # 1 m right at 2 m
    np.testing.assert_allclose(project_point(cam, [4.0, 0.0, 0.2]), [160.0, 160.0])     # 1 m below at 4 m
    assert np.isnan(project_point(cam, [-1.0, 0.0, 1.2])).all()                         # behind the camera
    many = project_point(cam, np.array([[5.0, 0.0, 1.2], [2.0, 1.0, 2.2]]))
    np.testing.assert_allclose(many, [[160.0, 120.0], [80.0, 40.0]])
    # turned to face +y, pitched down 45°: the floor point 1.2 m ahead is the image centre
    down = Camera(np.array([0.0, 0.0, 1.2]), yaw=math.pi / 2, pitch=-math.pi / 4)
    np.testing.assert_allclose(project_point(down, [0.0, 1.2, 0.0]), [160.0, 120.0], atol=1e-9)


def test_observer_camera_follows_head_turns():
    scn = scene()
    cam = observer_camera(scn, "P", t=0.0)
    np.testing.assert_allclose(cam.position, [7.0, -1.0, 1.2])
    assert cam.yaw == pytest.approx(math.pi)
    assert observer_camera(scn, "P", t=2.0).yaw == pytest.approx(math.pi / 2)
    with pytest.raises(InputError):
        observer_camera(scn, "nobody")


def test_rendered_frame_shows_the_robot_where_it_projects():
    scn = scene()
    traj = polyline_trajectory([[2.0, 0.5], [3.0, 0.5]])
    view = ObserverView(scn, "O", width=160, height=120)
    frame = view.render(traj, 0.0)
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    cam = view.camera(0.0)
    u, v = project_point(cam, [2.0, 0.5, 0.5])                   # the middle of the robot's body
    robot = np.array([int(COLOURS["robot"][i:i + 2], 16) for i in (1, 3, 5)])
    assert np.abs(frame[int(v), int(u)].astype(int) - robot).max() <= 3
    # elsewhere on that row, away from the robot, is not robot-coloured
    far = int(u + 40) if u < 100 else int(u - 40)
    assert np.abs(frame[int(v), far].astype(int) - robot).max() > 10
    # a later frame: the robot moved 1 m to +x (toward O) and projects lower and larger
    frame2 = view.render(traj, traj[-1, 0])
    u2, v2 = project_point(cam, [3.0, 0.5, 0.5])
    assert np.abs(frame2[int(v2), int(u2)].astype(int) - robot).max() <= 3
    assert v2 > v


def test_still_and_video(tmp_path):
    scn = scene()
    traj = polyline_trajectory([[0.0, 0.0], [2.0, 0.5]], speed=0.5)   # 4.1 s
    still = render_observer_view(scn, traj, 0, tmp_path / "still.png", t=1.0, width=96, height=72)
    assert still["frames"] == 1 and Image.open(tmp_path / "still.png").size == (96, 72)
    vid = render_observer_view(scn, traj, "O", tmp_path / "v.gif", fps=2, width=96, height=72)
    with Image.open(tmp_path / "v.gif") as im:
        assert im.n_frames == vid["frames"] == 10                     # t = 0, 0.5, …, 4.0 and the end
    with pytest.raises(InputError):
        render_observer_view(scn, traj, 0, tmp_path / "v.avi")
    with pytest.raises(InputError):
        render_observer_view(scn, traj, 0, tmp_path / "v.gif", fps=0)


def test_study_stimuli(tmp_path):
    scn = scene()
    traj = polyline_trajectory([[0.0, 0.0], [4.0, 0.5]], speed=0.5, dt=0.1)   # ≈ 8 s
    man = render_study_stimuli(scn, traj, "O", tmp_path / "stim", fps=2, width=80, height=60)
    files = sorted(p.name for p in (tmp_path / "stim").iterdir())
    assert files == ["birdseye.gif", "observer_cut1_0-25.gif", "observer_cut2_25-50.gif", "observer_cut3_50-75.gif",
                     "observer_full.gif", "stimuli.json"]
    frames = {v["file"]: v["frames"] for v in man["videos"]}
    for name, n in frames.items():
        with Image.open(tmp_path / "stim" / name) as im:
            assert im.n_frames == n
    assert frames["observer_full.gif"] == frames["birdseye.gif"] == 18
    assert 4 <= frames["observer_cut2_25-50.gif"] <= 5
    assert json.loads((tmp_path / "stim" / "stimuli.json").read_text())["viewpoint"] == "O"
    cum = render_study_stimuli(scn, traj, 0, tmp_path / "cum", fps=2, width=80, height=60, cumulative=True,
                               birdseye=False)
    assert [v["file"] for v in cum["videos"]][1:] == ["observer_cut1_0-25.gif", "observer_cut2_0-50.gif",
                                                     "observer_cut3_0-75.gif"]


def test_the_study_camera_is_the_perception_camera_model():
    # issue 13: one pinhole model; the study camera is perception.camera's intrinsics and head pose
    from legibot_jax.perception.camera import HeadCameraMount, PinholeCamera, Transform

    cam = Camera(np.array([1.0, -2.0, 1.2]), yaw=0.7, pitch=math.radians(-12.0), hfov=math.radians(80.0),
                 width=300, height=200)
    k = cam.intrinsics
    assert isinstance(k, PinholeCamera) and (k.fx, k.fy) == (cam.focal, cam.focal)
    assert (k.cx, k.cy, k.width, k.height) == (149.5, 99.5, 300, 200) and not k.distorted
    # the pose is a head mount at the eye with pan = yaw, tilt = -pitch
    mount = HeadCameraMount(pivot=np.zeros(3), offset=np.zeros(3), pan_limits=(-4, 4), tilt_limits=(-2, 2))
    want = Transform.from_pose2d([1.0, -2.0], 0.0) @ mount.base_from_optical(0.7, math.radians(12.0))
    np.testing.assert_allclose(cam.world_from_optical.R, want.R, atol=1e-12)
    np.testing.assert_allclose(cam.world_from_optical.t, [1.0, -2.0, 1.2])
    pts = np.array([[4.0, 0.0, 1.0], [3.0, -1.0, 0.3], [2.0, 1.0, 2.0]])
    uv, front = k.project(want.inverse().apply(pts - [0.0, 0.0, 1.2]))
    assert front.all()
    np.testing.assert_allclose(project_point(cam, pts), uv + 0.5, atol=1e-9)   # edges = centres + 0.5
    r, u, f = cam.basis()
    assert np.dot(r, f) == pytest.approx(0.0, abs=1e-12) and u[2] > 0           # right, up, forward


def test_the_outline_hull_is_convex_counter_clockwise_and_contains_every_point():
    from legibot_jax.evaluation.render import _hull

    pts = np.random.default_rng(3).normal(size=(48, 2))
    h = _hull(pts)
    edges = np.roll(h, -1, axis=0) - h
    # Every point lies on the left of (or on) every edge of a counter-clockwise convex polygon.
    cross = edges[:, None, 0] * (pts[None, :, 1] - h[:, None, 1]) - edges[:, None, 1] * (pts[None, :, 0] - h[:, None, 0])
    assert len(h) >= 3 and np.all(cross >= -1e-12)
    assert set(map(tuple, h)) <= set(map(tuple, pts))
    np.testing.assert_array_equal(_hull(np.array([[2.0, 2.0], [0.0, 0.0], [1.0, 1.0]])), [[0.0, 0.0], [2.0, 2.0]])
