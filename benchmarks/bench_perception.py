"""Perception benchmarks: time per frame for 10 people (excluding the neural detector) and the grid update.

Run ``python benchmarks/bench_perception.py``; it prints a markdown table. ``run()`` returns the
rows as dicts with keys ``benchmark``, ``value``, ``unit``, ``note``.

* **people pipeline, 10 people** — :meth:`PerceptionPipeline.process` per camera frame: depth
  sampling (5 × 5 median per keypoint from a depth *image*, as on the robot), deprojection to the
  world, leg/torso positions, head pose, tracker (predict, association, update). The keypoints
  come from the synthetic sensor, rendered beforehand; rendering is not timed (it stands in for
  the neural detector and the depth camera).
* **grid update per scan** — :meth:`LogOddsGrid.update` for a 360-beam, 10 m scan in the
  restaurant scene, at 0.1 m and 0.05 m cells.
* **distance grid** — :func:`distance_grid` of the restaurant grid (what ``/map`` publishing adds).
* **synthetic sensor frame** — :meth:`SyntheticSensor.observe` for the same 10 people (for
  information: it is the simulator, not perception).
* **real photo, MediaPipe BlazePose** — the neural detector itself on scikit-image's
  ``astronaut()`` (512 × 512, one person): :class:`MediaPipePoseDetector` per frame (person detector
  + full landmark model, static-image mode, after a warm-up call), and the rest of the pipeline for
  that frame (:meth:`PerceptionPipeline.process` with a 512 × 512 depth image). Skipped, with a
  note, if the ``[mediapipe]`` extra or scikit-image is missing.
"""

from __future__ import annotations

import math
import os
import sys
import platform
import time

import numpy as np
import scipy

from legibot_jax.perception.nodes import PerceptionPipeline
from legibot_jax.maps import distance_grid
from legibot_jax.perception.occupancy import LogOddsGrid
from legibot_jax.perception.people import measure_people
from legibot_jax.perception.synthetic import SyntheticSensor, World
from legibot_jax.scenario import Person, load_scenario

FRAMES = 60
DT = 0.1


def _ten_people() -> World:
    """Ten people strolling in front of the robot (at the origin, facing +x), at 3.5 and 6 m,
    spread across the field of view (±24°) so that all are detected."""
    rng = np.random.default_rng(0)
    people = []
    for i, ang in enumerate(np.radians(np.linspace(-24, 24, 10))):
        d = 3.5 if i % 2 == 0 else 6.0
        start = d * np.array([math.cos(ang), math.sin(ang)])
        v = rng.uniform(-0.05, 0.05, 2)
        end = start + v * FRAMES * DT
        people.append(Person(f"p{i}", 0.3, np.array([[0.0, *start], [FRAMES * DT, *end]])))
    return World(people=tuple(people))


def _timeit(fn, n: int) -> np.ndarray:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return np.array(out)


def _frames(sensor: SyntheticSensor, patch: int = 5):
    """Pre-render detections and a depth image per frame holding the depth around every keypoint."""
    cam = sensor.camera.intrinsics
    h = patch // 2
    frames = []
    for k in range(FRAMES):
        t = k * DT
        d, depth_fn, _ = sensor.observe(t, np.zeros(2), 0.0)
        img = np.full((cam.height, cam.width), np.nan, np.float32)
        c = np.rint(np.clip(d.keypoints.reshape(-1, 2), -10, 10000)).astype(int)
        off = np.arange(-h, h + 1)
        u = (c[:, 0:1, None] + off[None, None, :]).repeat(patch, 1).reshape(-1)
        v = (c[:, 1:2, None] + off[None, :, None]).repeat(patch, 2).reshape(-1)
        inside = (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
        img[v[inside], u[inside]] = depth_fn(u[inside], v[inside])
        frames.append((t, d, img))
    return frames


def photo_rows(n_detector: int = 30, n_pipeline: int = 200) -> list[dict]:
    """Detector and rest-of-pipeline time per frame on the astronaut photo (one person)."""
    try:
        from skimage import data
        from legibot_jax.perception.mediapipe_detector import MediaPipePoseDetector

        det = MediaPipePoseDetector()
    except Exception as e:  # noqa: BLE001 - a benchmark reports what it could not run
        return [dict(benchmark="real photo: MediaPipe BlazePose detector per frame", value="-", unit="ms",
                     note=f"skipped: {e}")]
    from legibot_jax.perception.camera import pepper_head_camera

    img = data.astronaut()
    h, w = img.shape[:2]
    det(img)  # warm-up: the first call builds the graph's delegates
    td = _timeit(lambda: det(img), n_detector)
    d = det(img)
    det.close()
    cam = pepper_head_camera(w, h)
    depth = np.full((h, w), 2.0, np.float32)
    pipe = PerceptionPipeline(cam)
    k = iter(range(10 ** 6))
    tp = _timeit(lambda: pipe.process(0.1 * next(k), d, depth, np.zeros(2), 0.0), n_pipeline)
    T = cam.world_from_optical(np.zeros(2), 0.0)
    tm = _timeit(lambda: measure_people(d, depth, cam, T), n_pipeline)
    return [
        dict(benchmark=f"real photo ({w}×{h}, 1 person): MediaPipe BlazePose detector per frame",
             value=round(1e3 * float(np.median(td)), 1), unit="ms",
             note=f"median of {n_detector}, p90 {1e3 * np.percentile(td, 90):.1f} ms; full model, "
                  f"{len(d)} detection; mediapipe {det.version}"),
        dict(benchmark="  rest of the pipeline for that frame (depth → world → tracker → head pose)",
             value=round(1e3 * float(np.median(tp)), 3), unit="ms",
             note=f"PerceptionPipeline.process, median of {n_pipeline}; of which measure_people "
                  f"{1e3 * np.median(tm):.3f} ms"),
    ]


def run() -> list[dict]:
    rows = []
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    machine = (f"{platform.machine()}, {os.cpu_count()} cores, load {load:.1f}, numpy {np.__version__}, "
               f"scipy {scipy.__version__}")

    # ---- people pipeline, 10 people ----------------------------------------------------------
    world = _ten_people()
    sensor = SyntheticSensor(world, seed=0)
    frames = _frames(sensor)
    n_det = np.mean([len(f[1]) for f in frames])

    times = []
    for rep in range(5):
        pipe = PerceptionPipeline(sensor.camera)
        for t, d, img in frames:
            t0 = time.perf_counter()
            humans = pipe.process(rep * 100.0 + t, d, img, np.zeros(2), 0.0)
            times.append(time.perf_counter() - t0)
    times = np.array(times[len(frames):])  # skip the first pass (warm-up)
    rows.append(dict(benchmark="people pipeline per frame, 10 people (no detector)",
                     value=round(1e3 * float(np.median(times)), 3), unit="ms",
                     note=f"median of {len(times)} frames, p90 {1e3 * np.percentile(times, 90):.2f} ms; "
                          f"{n_det:.1f} detections/frame, {len(humans.ids)} tracks; goal ≤ 2 ms"))

    T = sensor.camera.world_from_optical(np.zeros(2), 0.0)
    _, d, img = frames[0]
    tm = _timeit(lambda: measure_people(d, img, sensor.camera, T), 300)
    rows.append(dict(benchmark=f"  of which: keypoints → world positions + head pose ({len(d)} detections)",
                     value=round(1e3 * float(np.median(tm)), 3), unit="ms", note="measure_people, median of 300"))

    to = _timeit(lambda: sensor.observe(1.0, np.zeros(2), 0.0), 30)
    rows.append(dict(benchmark="synthetic sensor frame, 10 people (simulator, not perception)",
                     value=round(1e3 * float(np.median(to)), 2), unit="ms",
                     note="keypoints + LIDAR scan; each depth lookup is extra"))

    # ---- grid ---------------------------------------------------------------------------------
    scn = load_scenario("restaurant-s1-target0")
    s2 = SyntheticSensor(scn, seed=0)
    scans = [s2.observe(0.1 * k, np.array([0.0, 3.5 - 0.05 * k]), -math.pi / 2)[2] for k in range(40)]
    lo = np.minimum(scn.segments[:, :2].min(0), scn.segments[:, 2:].min(0))
    hi = np.maximum(scn.segments[:, :2].max(0), scn.segments[:, 2:].max(0))
    for res in (0.1, 0.05):
        g = LogOddsGrid.covering(lo, hi, res, margin=1.0)
        it = iter(scans * 10)
        tg = _timeit(lambda: g.update(next(it)), 300)
        rows.append(dict(benchmark=f"grid update per scan ({res} m cells)", value=round(1e3 * float(np.median(tg)), 3),
                         unit="ms", note=f"360 beams, 10 m range, grid {g.shape[0]}×{g.shape[1]}; "
                                         f"p90 {1e3 * np.percentile(tg, 90):.2f} ms"))
        occ = g.to_occupancy_map(0.0)
        td = _timeit(lambda: distance_grid(occ), 100)
        rows.append(dict(benchmark=f"distance grid (EDT) ({res} m cells)", value=round(1e3 * float(np.median(td)), 3),
                         unit="ms", note=f"grid {g.shape[0]}×{g.shape[1]}, scipy.ndimage.distance_transform_edt"))
    rows += photo_rows()
    for r in rows:
        r["note"] += f" [{machine}]" if r is rows[0] else ""
    return rows


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _table import markdown

    print(markdown(run()))
