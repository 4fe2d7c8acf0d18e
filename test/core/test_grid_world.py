"""The grid world: map_server maps, the lidar against a brute-force traversal, the scan grid,
coverage of the reachable free area."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from graph_opt.core.grid.world import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    GridMap,
    MapError,
    ScanGrid,
    beam_angles,
    cast_rays,
    coverage,
    load_map,
    pick_start,
    reachable_free,
    write_map,
)

MAPS = Path(__file__).resolve().parents[2] / 'graph_opt' / 'data' / 'maps'


def _two_rooms() -> np.ndarray:
    """8 x 5 m at 0.1 m: two rooms joined by a 1 m door, a pillar in the first."""
    occupied = np.ones((50, 80), dtype=bool)
    occupied[2:48, 2:38] = False
    occupied[2:48, 41:78] = False
    occupied[20:30, 38:41] = False  # the door
    occupied[10:14, 10:14] = True  # a pillar
    return occupied


def _world(tmp_path: Path) -> GridMap:
    return load_map(write_map(tmp_path / 'rooms.yaml', _two_rooms(), 0.1, (-1.0, 2.0)))


def test_round_trip_keeps_cells_origin_and_orientation(tmp_path: Path) -> None:
    world = _world(tmp_path)
    assert world.shape == (50, 80)
    assert world.resolution == pytest.approx(0.1)
    assert world.origin == (pytest.approx(-1.0), pytest.approx(2.0))
    np.testing.assert_array_equal(world.occupied, _two_rooms())
    np.testing.assert_array_equal(world.free, ~_two_rooms())
    # The pillar's cell (row 11, col 11) is at origin + 1.15 m in x and y; row 0 is the bottom.
    assert world.cell_of(np.array([-1.0 + 1.15, 2.0 + 1.15])).tolist() == [11, 11]
    assert not world.is_free(np.array([0.15, 3.15]))
    assert world.is_free(np.array([0.5, 3.5]))
    # The PGM's first row is the map's top: row 49, all wall.
    raw = (tmp_path / 'rooms.pgm').read_bytes()
    assert raw.startswith(b'P5\n80 50\n255\n')
    assert set(raw[len(b'P5\n80 50\n255\n') :][:80]) == {0}


def test_round_trip_keeps_unknown_cells(tmp_path: Path) -> None:
    # write_map draws unknown as map_saver's 205 grey; its YAML's free_thresh must keep that
    # grey unknown when map_server's rule reads the file back (205 is free under 0.25).
    occupied = _two_rooms()
    free = ~occupied
    free[:, 41:] = False  # the second room unknown
    world = load_map(write_map(tmp_path / 'half.yaml', occupied, 0.1, free=free))
    np.testing.assert_array_equal(world.occupied, occupied)
    np.testing.assert_array_equal(world.free, free)
    unknown = ~world.free & ~world.occupied
    assert int(unknown.sum()) == int((~occupied[:, 41:]).sum()) > 0


def test_map_server_thresholds_and_negate(tmp_path: Path) -> None:
    pixels = np.array([[0, 100, 205, 254]], dtype=np.uint8)
    (tmp_path / 'm.pgm').write_bytes(b'P5\n# made here\n4 1\n255\n' + pixels.tobytes())
    yaml = 'image: m.pgm\nresolution: 0.5\norigin: [0, 0, 0]\n'
    (tmp_path / 'a.yaml').write_text(
        yaml + 'negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n'
    )
    world = load_map(tmp_path / 'a.yaml')
    # p = (255 - v) / 255: 1.0, 0.61, 0.196, 0.004
    assert world.occupied[0].tolist() == [True, False, False, False]
    assert world.free[0].tolist() == [False, False, False, True]
    (tmp_path / 'b.yaml').write_text(yaml + 'negate: 1\n')
    world = load_map(tmp_path / 'b.yaml')  # p = v / 255: 0, 0.39, 0.80, 0.996
    assert world.occupied[0].tolist() == [False, False, True, True]
    assert world.free[0].tolist() == [True, False, False, False]


def test_plain_pgm_of_another_maximum_and_a_negative_origin(tmp_path: Path) -> None:
    # map_server scales a pixel by the image's maximum: 80 of 100 is shade 0.8, occupancy 0.2,
    # unknown above free_thresh 0.196; 16 of 100 is occupancy 0.84, occupied.
    (tmp_path / 'p.pgm').write_text('P2\n# plain\n3 2\n100\n100 80 16\n16 80 100\n')
    (tmp_path / 'p.yaml').write_text(
        'image: p.pgm\nresolution: 0.05\norigin: [-15.0, -8.5, 0.0]\nnegate: 0\n'
        'occupied_thresh: 0.65\nfree_thresh: 0.196\n'
    )
    world = load_map(tmp_path / 'p.yaml')
    # Row 0 is the image's last line.
    assert world.free.tolist() == [[False, False, True], [True, False, False]]
    assert world.occupied.tolist() == [[True, False, False], [False, False, True]]
    assert world.origin == (pytest.approx(-15.0), pytest.approx(-8.5))
    assert world.cell_of(np.array([-15.0 + 0.125, -8.5 + 0.025])).tolist() == [0, 2]
    np.testing.assert_allclose(world.centre_of(np.array([1, 0])), [-14.975, -8.425])


@pytest.mark.parametrize(
    ('text', 'field'),
    [
        ('resolution: 0.1\norigin: [0, 0, 0]\n', '`image`'),
        ('image: m.pgm\norigin: [0, 0, 0]\n', '`resolution`'),
        ('image: m.pgm\nresolution: -1\norigin: [0, 0, 0]\n', '`resolution`'),
        ('image: m.pgm\nresolution: 0.1\norigin: [0, 0]\n', '`origin`'),
        ('image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0.5]\n', 'yaw'),
        ('image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nmode: scale\n', '`mode`'),
        ('image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nfree_thresh: 0.9\n', 'free_thresh'),
        ('image: gone.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n', 'gone.pgm'),
        ('image: bad.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n', 'not a PGM'),
        ('image: short.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n', 'the header says 4'),
        ('[1, 2]\n', 'mapping'),
        (
            'image: m.pgm\nmode: trinary\nresol',  # cut short
            "map.yaml:3: not YAML: could not find expected ':'",
        ),
    ],
)
def test_refusals_name_the_file_and_field(tmp_path: Path, text: str, field: str) -> None:
    (tmp_path / 'm.pgm').write_bytes(b'P5\n2 2\n255\n' + bytes(4))
    (tmp_path / 'bad.pgm').write_bytes(b'P6\n2 2\n255\n' + bytes(12))
    (tmp_path / 'short.pgm').write_bytes(b'P5\n2 2\n255\n' + bytes(2))
    (tmp_path / 'map.yaml').write_text(text)
    with pytest.raises(MapError, match='map.yaml|pgm') as info:
        load_map(tmp_path / 'map.yaml')
    assert field in str(info.value)


def _exact_range(world: GridMap, pose: np.ndarray, angle: float, max_range: float) -> float:
    """The distance along one beam to the first occupied cell it enters, by walking the cells
    it crosses one boundary at a time (Amanatides and Woo), in plain Python."""
    x, y = (
        (pose[0] - world.origin[0]) / world.resolution,
        (pose[1] - world.origin[1]) / (world.resolution),
    )
    dx, dy = math.cos(pose[2] + angle), math.sin(pose[2] + angle)
    col, row = math.floor(x), math.floor(y)
    step_c, step_r = (1 if dx > 0 else -1), (1 if dy > 0 else -1)
    next_c = ((col + (step_c > 0)) - x) / dx if dx else math.inf
    next_r = ((row + (step_r > 0)) - y) / dy if dy else math.inf
    delta_c, delta_r = (abs(1 / dx) if dx else math.inf), (abs(1 / dy) if dy else math.inf)
    t = 0.0
    h, w = world.shape
    while t * world.resolution <= max_range:
        if not (0 <= row < h and 0 <= col < w) or world.occupied[row, col]:
            return t * world.resolution
        if next_c < next_r:
            t, col, next_c = next_c, col + step_c, next_c + delta_c
        else:
            t, row, next_r = next_r, row + step_r, next_r + delta_r
    return math.inf


def test_cast_rays_against_a_cell_walk(tmp_path: Path) -> None:
    world = _world(tmp_path)
    angles = beam_angles(720)
    step = world.resolution / 2
    for pose in ([0.55, 3.05, 0.3], [3.37, 4.41, -2.0], [4.12, 5.63, 1.1]):
        pose_array = np.array(pose)
        ranges = cast_rays(world, pose_array, angles, 6.0)
        exact = np.array([_exact_range(world, pose_array, a, 6.0) for a in angles])
        finite = np.isfinite(exact)
        # Never short of the exact crossing; at most one marching step past it, but for beams
        # that clip a corner for less than a step.
        assert (ranges[finite] >= exact[finite] - 1e-9).all()
        close = np.abs(ranges[finite] - exact[finite]) <= step + 1e-9
        assert close.mean() > 0.97
        assert np.isinf(ranges[~finite]).all() or (ranges[~finite] > 6.0 - step).all()


def test_scan_grid_maps_what_the_lidar_saw(tmp_path: Path) -> None:
    world = _world(tmp_path)
    grid = ScanGrid(world.shape, world.resolution, world.origin)
    assert (grid.values() == UNKNOWN).all()
    pose = np.array([1.5, 4.5, 0.0])
    angles = beam_angles(720)
    ranges = cast_rays(world, pose, angles, 10.0)
    grid.add_scan(pose, angles, ranges, 10.0)
    values = grid.values()
    assert set(np.unique(values)) == {UNKNOWN, FREE, OCCUPIED}
    # Every cell it calls occupied is a wall, every free one free in truth.
    assert world.occupied[values == OCCUPIED].all()
    assert world.free[values == FREE].all()
    # The first room is seen; behind the pillar and in the second room, mostly not.
    first = np.zeros(world.shape, dtype=bool)
    first[2:48, 2:38] = True
    assert np.mean(values[first & world.free] == FREE) > 0.85
    assert np.mean(values[:, 45:78] == UNKNOWN) > 0.4
    # Taking the scan back leaves nothing.
    grid.add_scan(pose, angles, ranges, 10.0, weight=-1)
    assert (grid.values() == UNKNOWN).all()


def test_reachable_free_and_coverage(tmp_path: Path) -> None:
    occupied = _two_rooms()
    occupied[20:30, 38:41] = True  # close the door
    world = load_map(write_map(tmp_path / 'shut.yaml', occupied, 0.1))
    start = np.array([2.0, 2.5])
    region = reachable_free(world, start)
    assert region.sum() == (46 * 36 - 16)
    assert not region[:, 41:].any()
    values = np.full(world.shape, UNKNOWN, dtype=np.int8)
    assert coverage(values, region) == 0.0
    values[region] = FREE
    values[:25] = UNKNOWN
    assert coverage(values, region) == pytest.approx(np.count_nonzero(region[25:]) / region.sum())
    # A robot of radius 0.25 m stands 3 cells from walls; the region grows back to the walls.
    inflated = reachable_free(world, start, radius=0.25)
    assert inflated.sum() == pytest.approx(region.sum(), rel=0.02)
    with pytest.raises(Exception, match='not a free cell'):
        reachable_free(world, np.array([3.85, 2.5]))
    with pytest.raises(Exception, match='0.25 m from a wall'):
        reachable_free(world, np.array([0.25, 0.25]), radius=0.25)


def test_bundled_maps_load_and_are_reachable() -> None:
    names = sorted(p.stem for p in MAPS.glob('*.yaml'))
    assert names == ['office_40m', 'rooms_20m', 'wing_56m']
    for name in names:
        world = load_map(MAPS / f'{name}.yaml')
        assert 20.0 <= max(world.size) <= 60.0
        start = pick_start(world, 0.3)
        region = reachable_free(world, start, radius=0.2)
        # Every room has a door: the robot can reach (almost) all the free space.
        assert region.sum() > 0.97 * world.free.sum()
