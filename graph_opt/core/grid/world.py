"""The true world of the grid simulation: map_server maps, a 2-D lidar, the grid SLAM would build.

* :func:`load_map` reads a map in map_server's format (a YAML file naming a PGM image,
  ``resolution``, ``origin``, ``negate``, ``occupied_thresh``, ``free_thresh``, ``mode``
  trinary); :func:`write_map` writes one (binary PGM, as ``map_saver`` does).
* :func:`cast_rays` is a vectorised 2-D lidar in the true map: the range of each beam to the
  first occupied cell, or the maximum range.
* :class:`ScanGrid` integrates scans as slam_toolbox's mapper does (hit and pass-through counts
  per cell) and gives the ``nav_msgs/OccupancyGrid`` values: -1 unknown, 0 free, 100 occupied.
* :func:`reachable_free` and :func:`coverage`: the true free space a robot can reach from its
  start (:func:`scipy.ndimage.label`) and the share of it the built grid knows;
  :func:`moved_values` resamples a built grid by a rigid transform (a SLAM's map frame aligned
  to the true one before it is compared).

Cells are ``(row, col)`` with row 0 at the origin's ``y`` (the bottom of the PGM image), as in
an OccupancyGrid's ``data``; a cell's centre is ``origin + (col + 0.5, row + 0.5) * resolution``.
A map's ``origin`` yaw must be 0 (map_server ignores it too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from graph_opt.core.base.errors import GraphOptError

BoolGrid = NDArray[np.bool_]
FloatArray = NDArray[np.float64]

#: OccupancyGrid values.
UNKNOWN, FREE, OCCUPIED = -1, 0, 100

_YAML_FIELDS = ('image', 'resolution', 'origin')


class MapError(GraphOptError):
    """A map file that cannot be read: names the file and the field."""


@dataclass(frozen=True)
class GridMap:
    """A true floor plan.

    Attributes
    ----------
    occupied, free
        ``(h, w)`` masks, row 0 at ``origin``'s ``y``; cells in neither are unknown.
    resolution
        Cell side [m].
    origin
        ``(x, y)`` of the lower-left corner of cell ``(0, 0)`` [m].
    source
        The file it was read from (``''`` when built in memory).
    """

    occupied: BoolGrid
    free: BoolGrid
    resolution: float
    origin: tuple[float, float]
    source: str = ''

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)`` in cells."""
        return (int(self.occupied.shape[0]), int(self.occupied.shape[1]))

    @property
    def size(self) -> tuple[float, float]:
        """``(width, height)`` in metres."""
        return (self.shape[1] * self.resolution, self.shape[0] * self.resolution)

    def cell_of(self, xy: FloatArray) -> NDArray[np.int64]:
        """``(..., 2)`` points in metres to ``(..., 2)`` cells ``(row, col)`` (maybe outside)."""
        points = np.asarray(xy, dtype=np.float64)
        col = np.floor((points[..., 0] - self.origin[0]) / self.resolution)
        row = np.floor((points[..., 1] - self.origin[1]) / self.resolution)
        return np.stack([row, col], axis=-1).astype(np.int64)

    def centre_of(self, cells: NDArray[np.int64]) -> FloatArray:
        """``(..., 2)`` cells ``(row, col)`` to the points ``(x, y)`` of their centres."""
        rc = np.asarray(cells, dtype=np.float64)
        x = self.origin[0] + (rc[..., 1] + 0.5) * self.resolution
        y = self.origin[1] + (rc[..., 0] + 0.5) * self.resolution
        return np.stack([x, y], axis=-1)

    def inside(self, cells: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Which ``(..., 2)`` cells lie in the grid."""
        h, w = self.shape
        return (
            (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)
        )

    def is_free(self, xy: FloatArray) -> NDArray[np.bool_]:
        """Which ``(..., 2)`` points lie in a free cell (outside the grid: not free)."""
        cells = self.cell_of(xy)
        ok = self.inside(cells)
        out = np.zeros(ok.shape, dtype=bool)
        out[ok] = self.free[cells[ok][:, 0], cells[ok][:, 1]]
        return out


def _field(data: dict[str, object], key: str, path: Path) -> object:
    if key not in data:
        raise MapError(f'{path}: no `{key}` field (map_server needs {", ".join(_YAML_FIELDS)})')
    return data[key]


def _number(data: dict[str, object], key: str, path: Path, default: float | None = None) -> float:
    value = data.get(key, default) if default is not None else _field(data, key, path)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise MapError(f'{path}: `{key}` must be a finite number, not {value!r}')
    return float(value)


def read_pgm(path: Path) -> NDArray[np.uint8]:
    """The pixels of a binary (P5) or plain (P2) 8-bit PGM image, ``(h, w)``, top row first.

    Raises
    ------
    MapError
        Not a PGM, a maximum value above 255, or fewer pixels than the header says.
    """
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise MapError(f'{path}: cannot read the image: {exc.strerror}') from None
    tokens: list[bytes] = []
    position = 0
    while len(tokens) < 4:
        while position < len(raw) and raw[position : position + 1].isspace():
            position += 1
        if raw[position : position + 1] == b'#':
            while position < len(raw) and raw[position : position + 1] not in (b'\n', b'\r'):
                position += 1
            continue
        start = position
        while position < len(raw) and not raw[position : position + 1].isspace():
            position += 1
        if start == position:
            raise MapError(f'{path}: a truncated PGM header')
        tokens.append(raw[start:position])
    magic = tokens[0]
    if magic not in (b'P5', b'P2'):
        raise MapError(f'{path}: not a PGM image (magic {magic!r}, expected P5 or P2)')
    try:
        width, height, maxval = (int(t) for t in tokens[1:])
    except ValueError:
        raise MapError(f'{path}: a PGM header with a non-integer size or maximum') from None
    if width <= 0 or height <= 0 or not 0 < maxval <= 255:
        raise MapError(f'{path}: PGM size {width}x{height}, maximum {maxval} (8-bit only)')
    if magic == b'P5':
        body = raw[position + 1 : position + 1 + width * height]
        if len(body) < width * height:
            raise MapError(f'{path}: {len(body)} pixels, the header says {width * height}')
        pixels = np.frombuffer(body, dtype=np.uint8).reshape(height, width)
    else:
        values = raw[position:].split()
        if len(values) < width * height:
            raise MapError(f'{path}: {len(values)} pixels, the header says {width * height}')
        pixels = np.array([int(v) for v in values[: width * height]], dtype=np.int64)
        pixels = pixels.reshape(height, width).clip(0, 255).astype(np.uint8)
    if maxval != 255:
        pixels = np.round(pixels.astype(np.float64) * 255.0 / maxval).astype(np.uint8)
    return pixels


def load_map(path: Path | str) -> GridMap:
    """A map in map_server's format (YAML + image), as ``nav2_map_server`` reads it.

    Parameters
    ----------
    path
        The YAML file; its ``image`` is relative to the YAML's folder (or absolute).

    Raises
    ------
    MapError
        Naming the file and the field: a missing or malformed field, ``mode`` other than
        ``trinary``, thresholds outside ``0 <= free_thresh < occupied_thresh <= 1``, an origin
        yaw other than 0, an unreadable or malformed image.

    Notes
    -----
    As map_server's trinary mode: a pixel of value ``v`` has occupancy
    ``p = (255 - v) / 255`` (``v / 255`` when ``negate`` is 1); ``p > occupied_thresh`` is
    occupied, ``p < free_thresh`` free, anything else unknown.
    """
    import yaml  # type: ignore[import-untyped]

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise MapError(f'{path}: cannot read: {exc.strerror}') from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f'{path}' if mark is None else f'{path}:{int(mark.line) + 1}'
        problem = getattr(exc, 'problem', None) or (str(exc).splitlines() or ['?'])[0]
        raise MapError(f'{where}: not YAML: {str(problem)[:200]}') from None
    if not isinstance(data, dict):
        raise MapError(f'{path}: a map YAML must be a mapping of fields')
    image = _field(data, 'image', path)
    if not isinstance(image, str) or not image:
        raise MapError(f'{path}: `image` must be a file name, not {image!r}')
    resolution = _number(data, 'resolution', path)
    if resolution <= 0:
        raise MapError(f'{path}: `resolution` must be positive, not {resolution:g}')
    origin = _field(data, 'origin', path)
    if not isinstance(origin, list) or len(origin) != 3:
        raise MapError(f'{path}: `origin` must be [x, y, yaw], not {origin!r}')
    ox, oy, yaw = (_number({'origin': v}, 'origin', path) for v in origin)
    if yaw != 0.0:
        raise MapError(f'{path}: `origin` yaw must be 0, not {yaw:g} (rotated maps unsupported)')
    negate = data.get('negate', 0)
    if negate not in (0, 1) or isinstance(negate, float):
        raise MapError(f'{path}: `negate` must be 0 or 1, not {negate!r}')
    occupied_thresh = _number(data, 'occupied_thresh', path, 0.65)
    free_thresh = _number(data, 'free_thresh', path, 0.25)
    if not 0.0 <= free_thresh < occupied_thresh <= 1.0:
        raise MapError(
            f'{path}: `free_thresh` {free_thresh:g} and `occupied_thresh` {occupied_thresh:g} '
            'must satisfy 0 <= free_thresh < occupied_thresh <= 1'
        )
    mode = data.get('mode', 'trinary')
    if mode != 'trinary':
        raise MapError(f'{path}: `mode` must be trinary, not {mode!r}')
    image_path = Path(image) if Path(image).is_absolute() else path.parent / image
    pixels = read_pgm(image_path)[::-1].astype(np.float64)
    p = pixels / 255.0 if negate else (255.0 - pixels) / 255.0
    return GridMap(
        occupied=p > occupied_thresh,
        free=p < free_thresh,
        resolution=resolution,
        origin=(ox, oy),
        source=str(path),
    )


def write_map(
    path: Path | str,
    occupied: BoolGrid,
    resolution: float,
    origin: tuple[float, float] = (0.0, 0.0),
    free: BoolGrid | None = None,
) -> Path:
    """Write ``path`` (YAML) and its binary PGM beside it, as ``map_saver`` does (trinary).

    Occupied cells are 0 (black), free 254, unknown 205; ``free`` defaults to every cell that is
    not occupied. Returns the YAML's path.

    Notes
    -----
    The YAML says ``free_thresh: 0.196``, as ROS 1's ``map_saver`` writes it, so that
    :func:`load_map` (and map_server) read the file back as written: a 205 pixel has occupancy
    ``50 / 255 = 0.19608``, unknown under 0.196. Under nav2 ``map_saver``'s default of 0.25 it
    would read back as free.
    """
    path = Path(path)
    occupied = np.asarray(occupied, dtype=bool)
    free_cells = ~occupied if free is None else np.asarray(free, dtype=bool) & ~occupied
    pixels = np.full(occupied.shape, 205, dtype=np.uint8)
    pixels[free_cells] = 254
    pixels[occupied] = 0
    image = path.with_suffix('.pgm')
    h, w = occupied.shape
    image.write_bytes(f'P5\n{w} {h}\n255\n'.encode() + pixels[::-1].tobytes())
    path.write_text(
        f'image: {image.name}\nmode: trinary\nresolution: {resolution:g}\n'
        f'origin: [{origin[0]:g}, {origin[1]:g}, 0]\nnegate: 0\n'
        'occupied_thresh: 0.65\nfree_thresh: 0.196\n'
    )
    return path


def beam_angles(count: int, fov: float = 2.0 * math.pi) -> FloatArray:
    """``count`` beam angles over ``fov`` radians, centred on 0 (robot frame)."""
    if count < 1:
        raise GraphOptError(f'a lidar needs at least one beam, not {count}')
    if fov >= 2.0 * math.pi:
        return np.arange(count, dtype=np.float64) * (2.0 * math.pi / count) - math.pi
    return np.linspace(-fov / 2.0, fov / 2.0, count)


def cast_rays(
    world: GridMap,
    pose: FloatArray,
    angles: FloatArray,
    max_range: float,
    step: float | None = None,
) -> FloatArray:
    """Ranges of a 2-D lidar at ``pose`` in the true map: vectorised ray marching.

    Parameters
    ----------
    world
        The true map; cells outside the grid count as occupied.
    pose
        ``(x, y, theta)`` of the sensor.
    angles
        ``(b,)`` beam angles in the sensor frame.
    max_range
        Beams that hit nothing within it return ``inf``.
    step
        Marching step [m] (default half a cell).

    Returns
    -------
    FloatArray
        ``(b,)``: the distance along each beam of the first sample inside an occupied cell
        (at most ``step`` beyond the exact crossing; a beam that clips a cell's corner for
        less than ``step`` may miss it), ``inf`` for none within ``max_range``.
    """
    step = world.resolution / 2.0 if step is None else step
    x, y, theta = (float(v) for v in pose[:3])
    distances = np.arange(1, int(math.ceil(max_range / step)) + 1, dtype=np.float64) * step
    distances = distances[distances <= max_range]
    heading = theta + np.asarray(angles, dtype=np.float64)
    points = np.empty((heading.size, distances.size, 2))
    points[..., 0] = x + np.cos(heading)[:, None] * distances[None, :]
    points[..., 1] = y + np.sin(heading)[:, None] * distances[None, :]
    cells = world.cell_of(points)
    ok = world.inside(cells)
    blocked = np.ones(ok.shape, dtype=bool)
    blocked[ok] = world.occupied[cells[ok][:, 0], cells[ok][:, 1]]
    hit = blocked.any(axis=1)
    first = np.argmax(blocked, axis=1)
    ranges = np.full(heading.size, np.inf)
    ranges[hit] = distances[first[hit]]
    return ranges


class ScanGrid:
    """The occupancy grid a 2-D laser SLAM builds from scans: hit and pass-through counts.

    Parameters
    ----------
    shape, resolution, origin
        The grid's extent (the true map's).
    occupancy_threshold
        A cell is occupied when ``hits / (hits + passes)`` exceeds it (slam_toolbox's
        ``occupancy_threshold`` default 0.1).
    min_pass_through
        Observations a cell needs before it is known (slam_toolbox's ``min_pass_through``
        default 2; 1 here by default, so one scan already maps what it saw).

    Notes
    -----
    As Karto's ``OccupancyGrid`` (slam_toolbox's mapper): every cell a beam passes through
    before its end point counts a pass, the end point's cell a hit; beams at maximum range count
    passes only.
    """

    def __init__(
        self,
        shape: tuple[int, int],
        resolution: float,
        origin: tuple[float, float],
        occupancy_threshold: float = 0.1,
        min_pass_through: int = 1,
    ) -> None:
        self.shape = shape
        self.resolution = resolution
        self.origin = origin
        self.occupancy_threshold = occupancy_threshold
        self.min_pass_through = min_pass_through
        self.hits = np.zeros(shape, dtype=np.int32)
        self.passes = np.zeros(shape, dtype=np.int32)
        self._frame = GridMap(np.zeros(shape, bool), np.zeros(shape, bool), resolution, origin)

    def add_scan(
        self,
        pose: FloatArray,
        angles: FloatArray,
        ranges: FloatArray,
        max_range: float,
        weight: int = 1,
    ) -> None:
        """Integrate one scan taken at ``pose`` (``(x, y, theta)``) in the grid's frame.

        ``weight`` -1 takes back a scan added at that pose (a SLAM moving a keyframe).
        """
        step = self.resolution
        x, y, theta = (float(v) for v in pose[:3])
        heading = theta + np.asarray(angles, dtype=np.float64)
        hit = np.isfinite(ranges)
        length = np.where(hit, ranges, max_range)
        distances = np.arange(0, int(math.ceil(max_range / step)) + 1, dtype=np.float64) * step
        # Pass-through samples stop half a cell short of the end point.
        keep = distances[None, :] < (length - step)[:, None]
        px = x + np.cos(heading)[:, None] * distances[None, :]
        py = y + np.sin(heading)[:, None] * distances[None, :]
        cells = self._frame.cell_of(np.stack([px[keep], py[keep]], axis=-1))
        cells = cells[self._frame.inside(cells)]
        size = self.shape[0] * self.shape[1]
        # Each cell counts once per scan, however many samples fall in it.
        seen = np.bincount(cells[:, 0] * self.shape[1] + cells[:, 1], minlength=size) > 0
        self.passes += weight * seen.reshape(self.shape)
        ends = np.stack(
            [x + np.cos(heading[hit]) * ranges[hit], y + np.sin(heading[hit]) * ranges[hit]],
            axis=-1,
        )
        end_cells = self._frame.cell_of(ends)
        end_cells = end_cells[self._frame.inside(end_cells)]
        struck = np.bincount(end_cells[:, 0] * self.shape[1] + end_cells[:, 1], minlength=size)
        self.hits += weight * (struck > 0).reshape(self.shape)

    def values(self) -> NDArray[np.int8]:
        """``(h, w)`` OccupancyGrid values: -1 unknown, 0 free, 100 occupied."""
        total = self.hits + self.passes
        out = np.full(self.shape, UNKNOWN, dtype=np.int8)
        known = total >= self.min_pass_through
        occupied = known & (self.hits > self.occupancy_threshold * total)
        out[known] = FREE
        out[occupied] = OCCUPIED
        return out


def reachable_free(world: GridMap, start: FloatArray, radius: float = 0.0) -> BoolGrid:
    """The true free cells connected (8-neighbours) to ``start``'s cell.

    With ``radius > 0``, connectivity is through cells at least ``radius`` from every occupied
    cell (where a robot of that radius can stand), and the result is those cells grown back by
    ``radius`` within the free space (what its sensor footprint can cover standing there).

    Raises
    ------
    GraphOptError
        ``start`` outside the grid or not free (after inflation).
    """
    standable = world.free.copy()
    if radius > 0:
        clearance = ndimage.distance_transform_edt(~world.occupied) * world.resolution
        standable &= clearance > radius
    cell = world.cell_of(np.asarray(start, dtype=np.float64)[:2])
    if not bool(world.inside(cell)) or not standable[cell[0], cell[1]]:
        raise GraphOptError(
            f'start ({float(start[0]):.2f}, {float(start[1]):.2f}) is not a free cell of the '
            f'map{" " + world.source if world.source else ""}'
            + (f' at least {radius:g} m from a wall' if radius > 0 else '')
        )
    labels, _ = ndimage.label(standable, structure=np.ones((3, 3), dtype=bool))
    region = labels == labels[cell[0], cell[1]]
    if radius > 0:
        grow = int(math.ceil(radius / world.resolution))
        disk = np.hypot(*np.mgrid[-grow : grow + 1, -grow : grow + 1]) <= grow
        region = ndimage.binary_dilation(region, structure=disk) & world.free
    return np.asarray(region, dtype=bool)


def coverage(values: NDArray[np.int8], reachable: BoolGrid) -> float:
    """Share of the ``reachable`` true free cells that the grid ``values`` knows (not -1)."""
    total = int(reachable.sum())
    if total == 0:
        return math.nan
    return float(np.count_nonzero(reachable & (values != UNKNOWN)) / total)


def moved_values(
    values: NDArray[np.int8],
    resolution: float,
    origin: tuple[float, float],
    rotation: FloatArray,
    translation: FloatArray,
) -> NDArray[np.int8]:
    """The grid ``values`` moved by the rigid transform ``x -> rotation @ x + translation``.

    Cell ``q`` of the result (same shape, resolution and origin) holds the value of the cell of
    ``values`` that contains ``rotation.T @ (centre(q) - translation)``; a point outside the grid
    is unknown (-1). This is how a SLAM map, drawn in its own frame, is laid over the true map
    once its frame is aligned to the true one (the ATE's alignment).

    Examples
    --------
    A shift by one cell:

    >>> grid = np.array([[0, 100, -1]], dtype=np.int8)
    >>> moved_values(grid, 1.0, (0.0, 0.0), np.eye(2), np.array([1.0, 0.0])).tolist()
    [[-1, 0, 100]]
    """
    rows, cols = values.shape
    r, c = np.mgrid[0:rows, 0:cols].astype(np.float64)
    x = origin[0] + (c + 0.5) * resolution - float(translation[0])
    y = origin[1] + (r + 0.5) * resolution - float(translation[1])
    rot = np.asarray(rotation, dtype=np.float64)
    px = rot[0, 0] * x + rot[1, 0] * y
    py = rot[0, 1] * x + rot[1, 1] * y
    col = np.floor((px - origin[0]) / resolution).astype(np.int64)
    row = np.floor((py - origin[1]) / resolution).astype(np.int64)
    inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
    out = np.full(values.shape, UNKNOWN, dtype=np.int8)
    out[inside] = values[row[inside], col[inside]]
    return out


def pick_start(world: GridMap, radius: float) -> FloatArray:
    """A deterministic free start: the cell farthest from every wall (ties: lowest row, col).

    Raises
    ------
    GraphOptError
        No cell at least ``radius`` from every occupied cell.
    """
    clearance = ndimage.distance_transform_edt(world.free) * world.resolution
    best = int(np.argmax(clearance))
    if clearance.reshape(-1)[best] <= radius:
        raise GraphOptError(f'{world.source or "the map"}: no free cell {radius:g} m from a wall')
    row, col = divmod(best, world.shape[1])
    return world.centre_of(np.array([row, col]))
