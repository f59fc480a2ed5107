"""Occupancy: the map_server loader, the distance grid, and log-odds LIDAR mapping."""

import math
from pathlib import Path

import numpy as np
import pytest

from legibot_jax.errors import InputError
from legibot_jax.maps import OccupancyMap, distance_grid, load_map_yaml, parse_flat_yaml, write_map_yaml
from legibot_jax.perception.occupancy import LogOddsGrid
from legibot_jax.perception.synthetic import SyntheticSensor, World
from legibot_jax.stack.messages import LaserScan

MAPS = Path(__file__).parent / "data" / "maps"


def _cell(m: OccupancyMap, x, y):
    j = int(math.floor((x - m.origin[0]) / m.resolution))
    i = int(math.floor((y - m.origin[1]) / m.resolution))
    return m.occupancy[i, j]


def test_loads_checked_in_map():
    m = load_map_yaml(MAPS / "room.yaml")
    assert m.occupancy.shape == (60, 80) and m.occupancy.dtype == np.int8
    assert m.resolution == 0.05
    np.testing.assert_allclose(m.origin, [-1.0, -0.5])
    assert set(np.unique(m.occupancy).tolist()) == {-1, 0, 100}
    # Walls on all four sides (the image's top row is the map's largest y).
    assert _cell(m, -0.98, 1.0) == 100 and _cell(m, 2.98, 1.0) == 100
    assert _cell(m, 1.0, -0.48) == 100 and _cell(m, 1.0, 2.48) == 100
    assert _cell(m, 2.25, 1.15) == 100  # the box, at world x 2.0–2.5, y 1.0–1.3
    assert _cell(m, 2.25, 0.95) == 0 and _cell(m, 2.25, 1.35) == 0
    assert _cell(m, -0.7, -0.2) == -1  # unknown patch, lower left
    assert _cell(m, 0.5, 1.0) == 0


def test_negate_and_scale_mode(tmp_path):
    (tmp_path / "room.pgm").write_bytes((MAPS / "room.pgm").read_bytes())
    (tmp_path / "neg.yaml").write_text("image: room.pgm\nresolution: 0.05\norigin: [-1.0, -0.5, 0.0]\nnegate: 1\n"
                                       "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    neg = load_map_yaml(tmp_path / "neg.yaml")
    assert _cell(neg, -0.98, 1.0) == 0 and _cell(neg, 0.5, 1.0) == 100  # black is free when negated
    (tmp_path / "scale.yaml").write_text("image: room.pgm\nresolution: 0.05\norigin: [-1.0, -0.5, 0.0]\n"
                                         "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.1\nmode: scale\n")
    sc = load_map_yaml(tmp_path / "scale.yaml")
    v = _cell(sc, -0.7, -0.2)  # value 205 → p = 0.196: between the thresholds → scaled 1..99
    assert 1 <= v <= 99
    assert _cell(sc, -0.98, 1.0) == 100 and _cell(sc, 0.5, 1.0) == 0


def test_write_then_load_round_trip(tmp_path):
    m = load_map_yaml(MAPS / "room.yaml")
    p = write_map_yaml(m, tmp_path / "copy.yaml")
    m2 = load_map_yaml(p)
    np.testing.assert_array_equal(m2.occupancy, m.occupancy)
    np.testing.assert_allclose(m2.origin, m.origin)
    assert m2.resolution == m.resolution


@pytest.mark.parametrize("text, field", [
    ("image: room.pgm\norigin: [0, 0, 0]\n", "resolution"),
    ("image: room.pgm\nresolution: -0.05\norigin: [0, 0, 0]\n", "resolution"),
    ("image: room.pgm\nresolution: 0.05\norigin: [0, 0]\nnegate: 2\n", "negate"),
    ("image: room.pgm\nresolution: 0.05\norigin: [0, 0, 0.5]\n", "origin"),
    ("image: room.pgm\nresolution: 0.05\norigin: zero\n", "origin"),
    ("image: missing.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n", "image"),
    ("image: room.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nfree_thresh: 0.9\n", "free_thresh"),
    ("image: room.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nmode: raw\n", "mode"),
    ("image: room.pgm\nresolution: 0.05\norigin:\n  - 0\n", "origin"),
])
def test_bad_map_yaml_names_field_and_file(tmp_path, text, field):
    (tmp_path / "room.pgm").write_bytes((MAPS / "room.pgm").read_bytes())
    y = tmp_path / "bad.yaml"
    y.write_text(text)
    with pytest.raises(InputError) as e:
        load_map_yaml(y)
    assert e.value.field == field or e.value.field.startswith("line")
    assert str(y) in str(e.value)


def test_missing_yaml_and_bad_pgm(tmp_path):
    with pytest.raises(InputError, match="nope.yaml"):
        load_map_yaml(tmp_path / "nope.yaml")
    (tmp_path / "bad.pgm").write_bytes(b"P6\n2 2\n255\n" + bytes(12))
    (tmp_path / "m.yaml").write_text("image: bad.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    with pytest.raises(InputError, match="PGM"):
        load_map_yaml(tmp_path / "m.yaml")


def test_flat_yaml_parser():
    d = parse_flat_yaml("# c\nimage: 'a b.pgm'  # comment\nresolution: 0.05\norigin: [-1.5, 2, 0.0]\nnegate: 0\n")
    assert d == {"image": "a b.pgm", "resolution": 0.05, "origin": [-1.5, 2, 0.0], "negate": 0}


def test_distance_grid_signed_and_matches_brute_force():
    occ = np.zeros((30, 40), np.int8)
    occ[10:14, 20:25] = 100
    occ[0:5, 0:5] = -1  # unknown counts as free
    m = distance_grid(OccupancyMap(0.0, occ, np.array([1.0, -2.0]), 0.1))
    d = m.distance
    assert d.shape == occ.shape and d.dtype == np.float32
    ii, jj = np.mgrid[0:30, 0:40]
    oi, oj = np.nonzero(occ == 100)
    brute = np.sqrt((ii[..., None] - oi) ** 2 + (jj[..., None] - oj) ** 2).min(-1) * 0.1 - 0.05
    free = occ != 100
    np.testing.assert_allclose(d[free], brute[free], atol=1e-6)
    assert (d[occ == 100] < 0).all()
    assert d[11, 22] == pytest.approx(-0.15)  # the obstacle's middle: 2 cells from the nearest free cell
    assert d[12, 19] == pytest.approx(0.05)  # right next to the obstacle: half a cell
    # No obstacle: a finite "far" everywhere.
    far = distance_grid(OccupancyMap(0.0, np.zeros((5, 5), np.int8), np.zeros(2), 0.1)).distance
    assert np.all(np.isfinite(far)) and far.min() > 0.5


def test_loaded_map_distance_grid_is_what_the_scenario_loader_uses():
    m = distance_grid(load_map_yaml(MAPS / "room.yaml"))
    # 1 m from the left wall's inner face (x = -0.9) at x = 0.1 → about 1 m.
    j = int((0.1 - m.origin[0]) / m.resolution)
    i = int((1.0 - m.origin[1]) / m.resolution)
    assert m.distance[i, j] == pytest.approx(1.0, abs=0.03)


def _scan(pose, ranges, rmin=0.05, rmax=5.0, amin=0.0, inc=None):
    ranges = np.asarray(ranges, float)
    inc = inc if inc is not None else 2 * math.pi / max(len(ranges), 1)
    return LaserScan(0.0, amin, inc, rmin, rmax, ranges, np.asarray(pose, float))


def test_max_range_clears_free_space_without_a_hit():
    g = LogOddsGrid((-3.0, -3.0), 0.1, (60, 60))
    # Beam 0 along +x: no return (inf); beam 1 along +y: hit at 2 m; beam 2: NaN; beam 3: too close.
    s = _scan((0.05, 0.05, 0.0), [np.inf, 2.0, np.nan, 0.01], rmax=2.5, inc=math.pi / 2)
    for _ in range(3):
        g.update(s)
    m = g.to_occupancy_map()
    assert (m.occupancy == 100).sum() == 1
    assert _cell(m, 0.05, 2.05) == 100  # the hit
    assert all(_cell(m, x, 0.05) == 0 for x in np.arange(0.05, 2.45, 0.1))  # cleared to range_max
    assert _cell(m, 2.65, 0.05) == -1  # not beyond it
    assert all(_cell(m, -x, 0.05) == -1 for x in np.arange(0.15, 2.0, 0.1))  # the NaN beam (−x) did nothing
    assert all(_cell(m, 0.05, -y) == -1 for y in np.arange(0.15, 2.0, 0.1))  # nor the too-close one (−y)
    # With clearing disabled, a no-return beam does nothing.
    g2 = LogOddsGrid((-3.0, -3.0), 0.1, (60, 60), clear_max_range=False)
    g2.update(_scan((0.05, 0.05, 0.0), [np.inf], rmax=2.5))
    assert np.all(g2.logodds == 0)


def test_traversal_visits_every_crossed_cell():
    g = LogOddsGrid((0.0, 0.0), 1.0, (10, 10))
    free, hit = g.traverse(_scan((0.5, 0.5, 0.0), [math.hypot(6.0, 3.0)], rmax=20.0,
                                 amin=math.atan2(3.0, 6.0)))
    cells = {(int(i // 10), int(i % 10)) for i in np.flatnonzero(free)}
    assert np.flatnonzero(hit).tolist() == [3 * 10 + 6]
    # A 4-connected path from the start cell to the hit cell's neighbour.
    assert (0, 0) in cells and (3, 6) not in cells
    for (i, j) in cells:
        if (i, j) != (0, 0):
            assert {(i - 1, j), (i, j - 1)} & (cells | {(0, 0)})
    assert len(cells) == 6 + 3  # |Δx| + |Δy| cells crossed, minus the hit cell, plus the start


def test_grid_from_synthetic_scans_matches_room_walls():
    # A 6 m × 4 m room with a pillar; the robot scans from three places.
    walls = np.array([[0, 0, 6, 0], [6, 0, 6, 4], [6, 4, 0, 4], [0, 4, 0, 0]], float)
    pillar = np.array([[4.0, 2.5, 0.3]])
    s = SyntheticSensor(World(segments=walls, circles=pillar), seed=0, range_noise=0.01, n_beams=720)
    g = LogOddsGrid.covering((0, 0), (6, 4), 0.05, margin=0.5)
    for xy in [(1.0, 1.0), (3.0, 2.0), (5.0, 1.0)]:
        for _ in range(2):
            g.update(s.observe(0.0, np.array(xy), 0.3)[2])
    m = g.to_occupancy_map()
    occ_i, occ_j = np.nonzero(m.occupancy == 100)
    cx = m.origin[0] + (occ_j + 0.5) * m.resolution
    cy = m.origin[1] + (occ_i + 0.5) * m.resolution
    # Distance of every occupied cell centre to the true geometry.
    d_wall = np.min([np.abs(cx - 0), np.abs(cx - 6), np.abs(cy - 0), np.abs(cy - 4)], axis=0)
    d_pil = np.abs(np.hypot(cx - 4.0, cy - 2.5) - 0.3)
    dist = np.minimum(d_wall, d_pil)
    assert len(dist) > 300
    assert np.mean(dist < 0.08) > 0.97  # occupied cells are on the walls
    # The walls are covered: samples along each wall hit an occupied cell within one cell.
    t = np.linspace(0.2, 0.8, 40)
    pts = np.concatenate([np.c_[6 * t, 0 * t], np.c_[6 + 0 * t, 4 * t], np.c_[6 * t, 4 + 0 * t], np.c_[0 * t, 4 * t]])
    occ = m.occupancy == 100
    covered = []
    for x, y in pts:
        j = int((x - m.origin[0]) / m.resolution)
        i = int((y - m.origin[1]) / m.resolution)
        covered.append(occ[max(i - 1, 0):i + 2, max(j - 1, 0):j + 2].any())
    assert np.mean(covered) > 0.95
    # Inside the room (away from walls and pillar), what is known is free.
    inner = (cx > 0.3) & (cx < 5.7) & (cy > 0.3) & (cy < 3.7) & (d_pil > 0.15)
    assert inner.sum() == 0
    assert _cell(m, 2.0, 2.0) == 0 and _cell(m, 4.0, 1.0) == 0
    # And the distance grid sees the walls.
    dm = distance_grid(m)
    i, j = int((2.0 - m.origin[1]) / 0.05), int((0.5 - m.origin[0]) / 0.05)
    assert dm.distance[i, j] == pytest.approx(0.5, abs=0.1)


def test_seed_from_static_map_and_shape_check():
    m = load_map_yaml(MAPS / "room.yaml")
    g = LogOddsGrid(m.origin, m.resolution, m.occupancy.shape)
    g.seed(m)
    np.testing.assert_array_equal(g.to_occupancy_map().occupancy, m.occupancy)
    with pytest.raises(InputError):
        LogOddsGrid(m.origin, m.resolution, (10, 10)).seed(m)


def test_scenario_loader_reads_a_map_through_this_module(tmp_path):
    from legibot_jax.scenario import load_scenario

    toml = tmp_path / "room.toml"
    toml.write_text(f'''name = "room"
[robot]
xy = [0.5, 1.0]
[[goals]]
name = "g"
xy = [2.0, 2.0]
target = true
[obstacles]
map = "{(MAPS / 'room.yaml').as_posix()}"
''')
    scn = load_scenario(toml)
    sdf, origin_centre, res = scn.grid
    assert sdf.shape == (60, 80) and res == 0.05
    np.testing.assert_allclose(origin_centre, [-1.0 + 0.025, -0.5 + 0.025])
    i, j = int((1.15 + 0.5) / 0.05), int((2.25 + 1.0) / 0.05)
    assert sdf[i, j] < 0 < sdf[int((1.0 + 0.5) / 0.05), int((0.5 + 1.0) / 0.05)]


def test_synthetic_lidar_sees_a_static_map():
    m = distance_grid(load_map_yaml(MAPS / "room.yaml"))
    grid = (m.distance, m.origin + 0.5 * m.resolution, m.resolution)
    s = SyntheticSensor(World(grid=grid), range_noise=0.0, n_beams=4, angle_min=0.0)
    r = s.observe(0.0, np.array([0.5, 1.0]), 0.0)[2].ranges  # beams +x, +y, -x, -y
    # Inner wall faces at x = -0.9, 2.9, y = -0.4, 2.4 (walls are 2 cells thick); the box at x = 2.0.
    np.testing.assert_allclose(r, [1.5, 1.4, 1.4, 1.4], atol=0.06)


# ---- PyYAML and Pillow do the parsing (issue 13, item 8) ----------------------------------------

def test_yaml_syntax_errors_name_the_line_and_the_file(tmp_path):
    y = tmp_path / "broken.yaml"
    y.write_text("image: room.pgm\nresolution: 0.05\norigin: [0, 0, 0\nnegate: 0\n")
    with pytest.raises(InputError) as e:
        load_map_yaml(y)
    assert e.value.field.startswith("line ") and str(y) in str(e.value)
    with pytest.raises(InputError) as e:
        parse_flat_yaml("image: room.pgm\nextra:\n  nested: 1\n", "m.yaml")
    assert e.value.field == "extra" and "m.yaml" in str(e.value)
    with pytest.raises(InputError) as e:
        parse_flat_yaml("- a\n- b\n", "m.yaml")
    assert e.value.field == "yaml"


@pytest.mark.parametrize("header, raster, want", [
    (b"P5\n3 1\n255\n", bytes([0, 205, 254]), [0, 205, 254]),
    (b"P2\n# ascii\n3 1\n255\n", b"0 205\n254\n", [0, 205, 254]),
    (b"P5\n3 1\n15\n", bytes([0, 5, 15]), [0, 85, 255]),  # maxval 15: rescaled to 0..255
    (b"P5\n3 1\n65535\n", np.array([0, 32896, 65535], ">u2").tobytes(), [0, 128, 255]),
])
def test_pgm_variants_read_through_pillow(tmp_path, header, raster, want):
    from legibot_jax.maps import read_pgm

    (tmp_path / "m.pgm").write_bytes(header + raster)
    np.testing.assert_array_equal(read_pgm(tmp_path / "m.pgm"), [want])
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 1e-1\norigin: [0, 0, 0]\n")  # 1e-1: a str to PyYAML
    m = load_map_yaml(tmp_path / "m.yaml")
    p = (255.0 - np.array(want)) / 255.0  # map_server's trinary thresholds, 0.65 and 0.196
    assert m.resolution == 0.1 and m.occupancy.tolist() == [np.where(p > 0.65, 100, np.where(p < 0.196, 0, -1)).tolist()]


def test_a_truncated_pgm_is_an_input_error_naming_the_image(tmp_path):
    (tmp_path / "t.pgm").write_bytes(b"P5\n4 4\n255\n" + bytes(5))
    (tmp_path / "t.yaml").write_text("image: t.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    with pytest.raises(InputError) as e:
        load_map_yaml(tmp_path / "t.yaml")
    assert e.value.field == "image" and "t.pgm" in str(e.value) and str(tmp_path / "t.yaml") in str(e.value)
