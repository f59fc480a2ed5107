"""Perception (the paper's §III-E): people, observers and obstacles from an RGB-D camera and a LIDAR.

Modules (numpy/scipy only; none of this is jitted):

* :mod:`~legibot_jax.perception.keypoints` — COCO-17 constants, :class:`PoseDetections`, the
  :class:`PoseDetector` protocol.
* :mod:`~legibot_jax.perception.detector` — :class:`UltralyticsPoseDetector` (optional extra).
* :mod:`~legibot_jax.perception.mediapipe_detector` — :class:`MediaPipePoseDetector`, BlazePose
  (optional extra ``[mediapipe]``; single person).
* :mod:`~legibot_jax.perception.camera` — pinhole + Brown–Conrady camera, Pepper's head mount,
  robust depth sampling.
* :mod:`~legibot_jax.perception.people` — world positions from leg joints (torso fallback).
* :mod:`~legibot_jax.perception.head_pose` — head position and heading.
* :mod:`~legibot_jax.perception.tracker` — constant-velocity Kalman multi-person tracker.
* :mod:`~legibot_jax.perception.occupancy` — map_server maps, log-odds LIDAR grid, distance grid.
* :mod:`~legibot_jax.perception.synthetic` — synthetic camera/LIDAR from scenario ground truth.
* :mod:`~legibot_jax.perception.nodes` — the pipeline and its bus nodes.
* :mod:`~legibot_jax.perception.commands` — ``legibot perceive``: one camera frame through the front end.
"""

from legibot_jax.perception.camera import (HeadCamera, HeadCameraMount, PinholeCamera, Transform,
                                           pepper_head_camera, sample_depth)
from legibot_jax.perception.detector import UltralyticsPoseDetector, detections_from_ultralytics
from legibot_jax.perception.keypoints import KEYPOINT_NAMES, PoseDetections, PoseDetector, RecordedPoseDetector
from legibot_jax.perception.mediapipe_detector import MediaPipePoseDetector
from legibot_jax.perception.nodes import GridNode, PeopleNode, PerceptionPipeline, SyntheticPerception
from legibot_jax.maps import distance_grid, load_map_yaml, write_map_yaml
from legibot_jax.perception.occupancy import LogOddsGrid
from legibot_jax.perception.people import PeopleMeasurement, PeopleParams, measure_people
from legibot_jax.perception.synthetic import SyntheticPerson, SyntheticSensor
from legibot_jax.perception.tracker import Tracker, TrackerParams

__all__ = [
    "HeadCamera", "HeadCameraMount", "PinholeCamera", "Transform", "pepper_head_camera", "sample_depth",
    "UltralyticsPoseDetector", "detections_from_ultralytics", "MediaPipePoseDetector",
    "KEYPOINT_NAMES", "PoseDetections", "PoseDetector", "RecordedPoseDetector",
    "GridNode", "PeopleNode", "PerceptionPipeline", "SyntheticPerception",
    "LogOddsGrid", "distance_grid", "load_map_yaml", "write_map_yaml",
    "PeopleMeasurement", "PeopleParams", "measure_people",
    "SyntheticPerson", "SyntheticSensor",
    "Tracker", "TrackerParams",
]
