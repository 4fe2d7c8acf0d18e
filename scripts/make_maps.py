"""Make the bundled floor plans of graph_opt/data/maps/ (map_server YAML + binary PGM).

Each plan is solid rock with free rectangles carved out (rooms, corridors, doors), so walls are
what is left between them (at least 0.2 m thick). Deterministic: running it again writes the
same bytes. ``--generate NAME:SEED:WxH`` writes, instead, a plan drawn at random from a seed:
two or three parallel corridors joined at both ends (loops), bands of rooms of random widths
between and beside them, each room with a door to a corridor and some with a door to the next
room (more loops). ``--hand-drawn`` writes two plans at 0.05 m that use what the others do not
of map_server's format (a negative origin, ``negate: 1``, other thresholds, unknown cells round
the building, a PGM comment, a plain P2 image of maximum 100): ``ell_05``, an L of corridors with
rooms behind 0.8 m doors and a maze of dead ends, and ``hall_05``, an open hall with pillars.

    .venv/bin/python scripts/make_maps.py [--out graph_opt/data/maps]
    .venv/bin/python scripts/make_maps.py --out out/maps --generate campus_a:7:48x30
    .venv/bin/python scripts/make_maps.py --out out/maps --hand-drawn
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from graph_opt.core.grid.world import write_map

RESOLUTION = 0.1
Rect = tuple[float, float, float, float]


def carve(size: tuple[float, float], rects: list[Rect]) -> np.ndarray:
    """Occupied cells of a ``size`` (metres) plan whose free space is ``rects``."""
    w, h = (int(round(v / RESOLUTION)) for v in size)
    occupied = np.ones((h, w), dtype=bool)
    for x0, y0, x1, y1 in rects:
        c0, c1 = int(round(x0 / RESOLUTION)), int(round(x1 / RESOLUTION))
        r0, r1 = int(round(y0 / RESOLUTION)), int(round(y1 / RESOLUTION))
        occupied[r0:r1, c0:c1] = False
    return occupied


def rooms_20m() -> tuple[tuple[float, float], list[Rect]]:
    """20 x 14 m: a corridor, three rooms on each side, two of them joined (one loop)."""
    rects: list[Rect] = [(0.5, 6.0, 19.5, 8.0)]  # corridor
    for i in range(3):
        x0 = 0.5 + i * 6.4
        rects.append((x0, 0.5, x0 + 6.0, 5.8))  # south rooms
        rects.append((x0, 8.2, x0 + 6.0, 13.5))  # north rooms
        rects.append((x0 + 2.5, 5.7, x0 + 3.5, 6.1))  # south doors
        rects.append((x0 + 2.5, 7.9, x0 + 3.5, 8.3))  # north doors
    rects.append((6.4, 10.0, 6.98, 11.0))  # north rooms 0-1 joined: a loop
    return (20.0, 14.0), rects


def office_40m() -> tuple[tuple[float, float], list[Rect]]:
    """40 x 30 m: a ring corridor round a central block of two rooms, offices outside it."""
    rects: list[Rect] = [
        (6.0, 6.0, 34.0, 8.0),
        (6.0, 22.0, 34.0, 24.0),  # ring: south and north
        (6.0, 6.0, 8.0, 24.0),
        (32.0, 6.0, 34.0, 24.0),  # ring: west and east
        (8.3, 8.3, 19.8, 21.7),
        (20.2, 8.3, 31.7, 21.7),  # central rooms
        (13.0, 7.9, 14.2, 8.4),
        (26.0, 21.6, 27.2, 22.1),  # their doors to the ring
        (19.7, 14.0, 20.3, 15.2),  # and to each other
    ]
    for i in range(4):  # south and north offices
        x0 = 6.0 + i * 7.0
        rects += [(x0, 0.5, x0 + 6.8, 5.7), (x0 + 3.0, 5.6, x0 + 4.0, 6.1)]
        rects += [(x0, 24.3, x0 + 6.8, 29.5), (x0 + 3.0, 23.9, x0 + 4.0, 24.4)]
    rects += [(0.5, 0.5, 5.7, 24.0), (5.6, 14.0, 6.1, 15.2)]  # west hall, door to the ring
    rects += [(5.6, 2.0, 6.1, 3.2)]  # and to the first south office: a second loop
    rects += [(34.3, 6.0, 39.5, 29.5), (33.9, 14.0, 34.4, 15.2)]  # east hall
    rects += [(33.9, 26.0, 34.4, 27.2)]  # and to the last north office: a third loop
    return (40.0, 30.0), rects


def wing_56m() -> tuple[tuple[float, float], list[Rect]]:
    """56 x 20 m: two parallel corridors joined at both ends and the middle (two loops)."""
    rects: list[Rect] = [
        (1.0, 4.0, 55.0, 6.0),
        (1.0, 14.0, 55.0, 16.0),  # corridors
        (1.0, 6.0, 3.0, 14.0),
        (53.0, 6.0, 55.0, 14.0),
        (27.0, 6.0, 29.0, 14.0),  # links
    ]
    for i in range(6):
        x0 = 3.3 + i * 7.9 if i < 3 else 29.3 + (i - 3) * 8.0
        rects += [(x0, 6.3, x0 + 7.4, 13.7)]  # rooms between the corridors
        door_y = (5.9, 6.4) if i % 2 == 0 else (13.6, 14.1)
        rects += [(x0 + 3.0, door_y[0], x0 + 4.2, door_y[1])]
    for i in range(5):  # rooms south of the south corridor and north of the north one
        x0 = 2.0 + i * 10.8
        rects += [(x0, 0.5, x0 + 10.4, 3.7), (x0 + 4.5, 3.6, x0 + 5.7, 4.1)]
        rects += [(x0, 16.3, x0 + 10.4, 19.5), (x0 + 4.5, 15.9, x0 + 5.7, 16.4)]
    return (56.0, 20.0), rects


def generated(seed: int, width: float, height: float) -> tuple[tuple[float, float], list[Rect]]:
    """A ``width`` x ``height`` m plan drawn from ``seed`` (see the module's docstring)."""
    rng = np.random.default_rng(seed)
    margin, wall, corridor, outer = 0.5, 0.3, 2.0, 3.2
    count = 2 if height < 26.0 else 3
    inner = (height - 2 * margin - 2 * outer - count * corridor - 2 * count * wall) / (count - 1)
    if inner < 4.0 or width < 20.0:
        raise SystemExit(f'--generate: {width:g} x {height:g} m is too small a plan')
    y = margin + outer + wall
    corridors = []
    for _ in range(count):
        corridors.append((y, y + corridor))
        y += corridor + 2 * wall + inner
    x0, x1 = margin + 2.0 + wall, width - margin - 2.0 - wall
    rects: list[Rect] = [(margin, corridors[0][0], margin + 2.0, corridors[-1][1])]
    rects.append((width - margin - 2.0, corridors[0][0], width - margin, corridors[-1][1]))
    rects += [(margin, a, width - margin, b) for a, b in corridors]
    bands = [(margin, corridors[0][0] - wall, (corridors[0],))]
    for (a0, a1), (b0, b1) in zip(corridors, corridors[1:], strict=False):
        bands.append((a1 + wall, b0 - wall, ((a0, a1), (b0, b1))))
    bands.append((corridors[-1][1] + wall, height - margin, (corridors[-1],)))
    for k, (y0, y1, beside) in enumerate(bands):
        left, right = (margin, width - margin) if k in (0, len(bands) - 1) else (x0, x1)
        edges = [left]
        while right - edges[-1] > 9.0 + wall:
            room = float(rng.uniform(4.0, min(9.0, right - edges[-1] - wall - 4.0)))
            edges.append(edges[-1] + room + wall)
        edges.append(right + wall)
        for i, (ra, rb) in enumerate(zip(edges, edges[1:], strict=False)):
            rb -= wall
            rects.append((ra, y0, rb, y1))
            door = float(rng.uniform(1.0, 1.4))
            dx = float(rng.uniform(ra + 0.5, rb - 0.5 - door))
            c0, c1 = beside[int(rng.integers(len(beside)))]
            if c1 <= y0:  # the corridor below the room
                rects.append((dx, c1 - 0.1, dx + door, y0 + 0.1))
            else:
                rects.append((dx, y1 - 0.1, dx + door, c0 + 0.1))
            if i + 2 < len(edges) and rng.uniform() < 0.3:  # a door to the next room
                dy = float(rng.uniform(y0 + 0.5, y1 - 1.5))
                rects.append((rb - 0.1, dy, rb + wall + 0.1, dy + 1.0))
    return (width, height), rects


def _cells(value: float, resolution: float) -> int:
    return int(round(value / resolution))


def _free_and_inside(
    size: tuple[float, float], outline: list[Rect], rects: list[Rect], resolution: float
) -> tuple[np.ndarray, np.ndarray]:
    """Free cells (``rects``) and the building's cells (``outline``), row 0 at the bottom."""
    w, h = (_cells(v, resolution) for v in size)
    free, inside = np.zeros((h, w), dtype=bool), np.zeros((h, w), dtype=bool)
    for mask, boxes in ((inside, outline), (free, rects)):
        for x0, y0, x1, y1 in boxes:
            c0, c1 = _cells(x0, resolution), _cells(x1, resolution)
            mask[_cells(y0, resolution) : _cells(y1, resolution), c0:c1] = True
    return free, inside


def ell_05(out: Path) -> Path:
    """30 x 22 m at 0.05 m, an L of 1.6 m corridors: rooms behind 0.8 m doors, a maze.

    Written with ``negate: 1`` (black free, white occupied), ``free_thresh`` 0.1,
    ``occupied_thresh`` 0.9, origin (-15, -8.5), grey 128 (unknown) round the building.
    """
    rects: list[Rect] = [(1.0, 4.0, 29.0, 5.6), (4.0, 4.0, 5.6, 21.0)]  # the L
    for i in range(4):  # south rooms
        x0 = 6.0 + i * 5.8
        rects += [(x0, 1.0, x0 + 5.5, 3.8), (x0 + 2.0, 3.7, x0 + 2.8, 4.1)]
    for i in range(3):  # north rooms of the east leg
        x0 = 9.8 + i * 6.4
        rects += [(x0, 5.8, x0 + 6.0, 8.0), (x0 + 3.0, 5.5, x0 + 3.8, 5.9)]
    for j in range(3):  # west rooms of the north leg
        y0 = 6.0 + j * 5.0
        rects += [(1.0, y0, 3.8, y0 + 4.7), (3.7, y0 + 2.0, 4.1, y0 + 2.8)]
    rects += [(1.0, 1.0, 3.8, 3.8), (1.6, 3.7, 2.4, 4.1)]  # the corner room
    rects += [  # the maze east of the north leg: 1 m passages, a loop and dead ends
        (5.5, 9.0, 9.0, 10.0), (8.0, 9.0, 9.0, 20.0), (5.5, 12.0, 8.1, 13.0),
        (6.0, 13.0, 7.0, 16.5), (5.5, 18.0, 8.1, 19.0), (8.0, 20.0, 9.0, 21.0),
        (6.2, 20.0, 8.1, 21.0), (8.9, 15.0, 9.3, 15.8),
    ]  # fmt: skip
    outline = [(0.5, 0.5, 29.5, 8.5), (0.5, 0.5, 9.5, 21.5)]
    free, inside = _free_and_inside((30.0, 22.0), outline, rects, 0.05)
    pixels = np.full(free.shape, 128, dtype=np.uint8)
    pixels[free], pixels[inside & ~free] = 0, 255
    h, w = pixels.shape
    header = f'P5\n# CREATOR: make_maps.py --hand-drawn\n{w} {h}\n255\n'
    (out / 'ell_05.pgm').write_bytes(header.encode() + pixels[::-1].tobytes())
    path = out / 'ell_05.yaml'
    path.write_text(
        'image: ell_05.pgm\nresolution: 0.050000\norigin: [-15.0, -8.5, 0.0]\nnegate: 1\n'
        'occupied_thresh: 0.9\nfree_thresh: 0.1\nmode: trinary\n'
    )
    return path


def hall_05(out: Path) -> Path:
    """28 x 18 m at 0.05 m: an open hall with 12 round and 2 square pillars, three rooms.

    Written as a plain (P2) PGM of maximum 100, dark grey walls, ROS 1 ``map_saver``'s 205
    unknown round the building and its ``free_thresh`` 0.196, no ``mode``, origin (3.2, -40.75).
    """
    rects: list[Rect] = [(0.6, 0.6, 20.0, 17.4)]  # the hall
    for j in range(3):  # rooms east of it, 0.8 m doors
        y0 = 0.6 + j * 5.7
        rects += [(20.3, y0, 27.4, y0 + 5.4), (19.9, y0 + 2.3, 20.4, y0 + 3.1)]
    rects += [(23.0, 5.9, 23.8, 6.4)]  # the first two rooms joined
    free, inside = _free_and_inside((28.0, 18.0), [(0.3, 0.3, 27.7, 17.7)], rects, 0.05)
    row, col = np.mgrid[0 : free.shape[0], 0 : free.shape[1]]
    for px in (4.0, 8.0, 12.0, 16.0):  # pillars 0.5 m across
        for py in (4.5, 9.0, 13.5):
            free &= np.hypot((col + 0.5) * 0.05 - px, (row + 0.5) * 0.05 - py) > 0.25
    pillars = _free_and_inside(
        (28.0, 18.0), [], [(10.0, 6.5, 10.6, 7.1), (6.0, 11.0, 6.8, 11.6)], 0.05
    )
    free &= ~pillars[0]
    pixels = np.full(free.shape, 205, dtype=np.float64)
    pixels[free], pixels[inside & ~free] = 254, 40
    plain = np.round(pixels * 100 / 255).astype(int)[::-1]
    h, w = plain.shape
    body = '\n'.join(' '.join(str(v) for v in line) for line in plain)
    (out / 'hall_05.pgm').write_text(f'P2\n{w} {h}\n100\n{body}\n')
    path = out / 'hall_05.yaml'
    path.write_text(
        'image: hall_05.pgm\nresolution: 0.05\norigin: [3.2, -40.75, 0]\nnegate: 0\n'
        'occupied_thresh: 0.65\nfree_thresh: 0.196\n'
    )
    return path


PLANS = {'rooms_20m': rooms_20m, 'office_40m': office_40m, 'wing_56m': wing_56m}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', type=Path, default=Path('graph_opt/data/maps'))
    parser.add_argument(
        '--generate',
        action='append',
        default=[],
        metavar='NAME:SEED:WxH',
        help='write a random plan of W x H metres from SEED instead of the bundled ones',
    )
    parser.add_argument(
        '--hand-drawn',
        action='store_true',
        help="write ell_05 and hall_05 (map_server's other options) instead of the bundled ones",
    )
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    if args.hand_drawn:
        for write in (ell_05, hall_05):
            print(f'{write(args.out)}: {write.__doc__.splitlines()[0]}')
        return
    plans = {}
    for text in args.generate:
        try:
            name, seed, size_text = text.split(':')
            w, h = (float(v) for v in size_text.split('x'))
            plans[name] = lambda s=int(seed), w=w, h=h: generated(s, w, h)
        except ValueError:
            parser.error(f'--generate: {text!r} is not NAME:SEED:WxH (e.g. campus_a:7:48x30)')
    for name, plan in (plans or PLANS).items():
        size, rects = plan()
        path = write_map(args.out / f'{name}.yaml', carve(size, rects), RESOLUTION)
        print(f'{path}: {size[0]:g} x {size[1]:g} m, {len(rects)} free rectangles')


if __name__ == '__main__':
    main()
