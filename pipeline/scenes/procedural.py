"""Procedural multi-room houses and apartments: the embedded default scene dataset.

World frame: y up, metres (see :mod:`pipeline.conventions`); the floor of level 0 is y = 0 and
the house footprint lies in x, z in [0, ~20]. A level is a set of rooms, each a union of
axis-aligned rectangles (L-shapes are two); walls of thickness ``t`` are centred on room
boundaries, each room emitting the half facing it (so walls carry the room's index and paint).
Doorways are holes with a 2 cm threshold, jambs and a lintel; stairs are straight solid
flights under a stairwell opening of the upper slab; ramps lead up to raised platforms.
Everything is deterministic from the seed.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import ndimage

from pipeline.scenes import furniture as fu
from pipeline.scenes.builder import MeshBuilder
from pipeline.scenes.mesh import SceneMesh
from pipeline.scenes.semantics import (
    CATEGORIES, EXTERIOR_WALL, Color, floor_color, instance_color, jitter, wall_color,
)

Rect = tuple[float, float, float, float]  # (x0, z0, x1, z1), metres
EPS = 1e-6
CELL = 0.1  # furniture occupancy grid cell (m)
JAMB = 0.06  # door-frame jamb width (m)
APPROACH = 0.8  # free floor kept at the low end of a ramp (m)


@dataclasses.dataclass(frozen=True)
class HouseConfig:
    """Generator settings (metres, degrees, probabilities); params.yaml ``scenes.procedural``."""

    area_range: tuple[float, float] = (60.0, 150.0)  # footprint per level, m^2
    rooms_range: tuple[int, int] = (4, 8)  # rooms per level, hallways included
    max_levels: int = 2  # 1 disables stairs
    stairs_prob: float = 0.4  # share of scenes with two levels joined by stairs
    ramp_prob: float = 0.4  # share of scenes with a ramp up to a raised platform
    apartment_prob: float = 0.35  # share of apartments among scenes without stairs
    lshape_prob: float = 0.5  # chance of an L-shaped room per level
    platform_prob: float = 0.3  # chance of a raised platform without ramp (an edge too high to climb)
    clutter_density: float = 1.0  # scales the number of optional items (0 = required furniture only)
    ceiling_height_range: tuple[float, float] = (2.5, 3.0)
    wall_thickness_range: tuple[float, float] = (0.1, 0.2)
    slab_thickness: float = 0.2
    door_width_range: tuple[float, float] = (0.85, 1.0)  # clear width between jambs
    door_height: float = 2.05
    corridor_width_range: tuple[float, float] = (1.2, 1.5)
    stair_rise_max: float = 0.19
    stair_run_range: tuple[float, float] = (0.26, 0.30)
    stair_width_range: tuple[float, float] = (0.95, 1.2)
    ramp_rise_range: tuple[float, float] = (0.3, 0.6)
    ramp_length_range: tuple[float, float] = (2.0, 4.0)
    door_clear_depth: float = 0.8  # furniture-free zone in front of each doorway
    walk_clearance: float = 0.3  # half-width of the walkway kept free between furniture
    max_extent: float = 19.0  # footprint side limit

    def validate(self) -> None:
        """Raise ValueError for inconsistent or out-of-range settings."""
        pairs = ("area_range", "rooms_range", "ceiling_height_range", "wall_thickness_range", "door_width_range",
                 "corridor_width_range", "stair_run_range", "stair_width_range", "ramp_rise_range",
                 "ramp_length_range")
        for name in pairs:
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"{name} must satisfy 0 < lo <= hi, got {(lo, hi)}")
        for name in ("stairs_prob", "ramp_prob", "apartment_prob", "lshape_prob", "platform_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.max_levels not in (1, 2):
            raise ValueError(f"max_levels must be 1 or 2, got {self.max_levels}")
        if self.area_range[0] < 30 or self.area_range[1] > 0.5 * self.max_extent**2:
            raise ValueError(f"area_range must lie in [30, {0.5 * self.max_extent ** 2:.0f}] m^2, got {self.area_range}")
        if self.rooms_range[0] < 3 or self.rooms_range[1] > 12:
            raise ValueError(f"rooms_range must lie in [3, 12], got {self.rooms_range}")
        if self.clutter_density < 0:
            raise ValueError(f"clutter_density must be >= 0, got {self.clutter_density}")
        if self.ceiling_height_range[0] < 2.2 or self.ceiling_height_range[1] > 4.0:
            raise ValueError(f"ceiling_height_range must lie in [2.2, 4.0], got {self.ceiling_height_range}")
        if self.wall_thickness_range[1] > 0.4:
            raise ValueError(f"wall_thickness_range must be <= 0.4 m, got {self.wall_thickness_range}")
        if not 0.05 <= self.slab_thickness <= 0.5:
            raise ValueError(f"slab_thickness must be in [0.05, 0.5], got {self.slab_thickness}")
        if self.door_width_range[0] < 0.8:
            raise ValueError(f"door_width_range must be >= 0.8 m, got {self.door_width_range}")
        if not 1.8 <= self.door_height < self.ceiling_height_range[0]:
            raise ValueError(f"door_height must be in [1.8, min ceiling height), got {self.door_height}")
        if self.corridor_width_range[0] < 1.2 or self.corridor_width_range[1] > 2.5:
            raise ValueError(f"corridor_width_range must lie in [1.2, 2.5], got {self.corridor_width_range}")
        if not 0.15 <= self.stair_rise_max <= 0.2:
            raise ValueError(f"stair_rise_max must be in [0.15, 0.2], got {self.stair_rise_max}")
        if self.stair_run_range[0] < 0.25 or self.stair_run_range[1] > 0.35:
            raise ValueError(f"stair_run_range must lie in [0.25, 0.35], got {self.stair_run_range}")
        if self.stair_width_range[0] < 0.9 or self.stair_width_range[1] > 2.0:
            raise ValueError(f"stair_width_range must lie in [0.9, 2.0], got {self.stair_width_range}")
        if math.degrees(math.atan2(self.ramp_rise_range[1], self.ramp_length_range[0])) > 30:
            raise ValueError("ramp too steep: max rise / min length must be under 30 degrees")
        if self.ramp_rise_range[1] > 1.0:
            raise ValueError(f"ramp_rise_range must be <= 1.0 m, got {self.ramp_rise_range}")
        if not 0.3 <= self.door_clear_depth <= 2.0 or not 0.1 <= self.walk_clearance <= 0.6:
            raise ValueError("door_clear_depth must be in [0.3, 2] and walk_clearance in [0.1, 0.6]")
        if not 8.0 <= self.max_extent <= 20.0:
            raise ValueError(f"max_extent must be in [8, 20], got {self.max_extent}")


@dataclasses.dataclass
class Room:
    """A room on one level: its type and rectangles (m, footprint frame)."""

    type: str
    rects: list[Rect]
    level: int = 0
    index: int = -1  # global index in the mesh's room list


@dataclasses.dataclass
class Door:
    """A doorway hole on the wall line ``x = c`` (axis "x") or ``z = c`` (axis "z"), spanning
    ``[lo, hi]`` along the line (m); ``rooms`` are level-local room ids (-1 outside)."""

    axis: str
    c: float
    lo: float
    hi: float
    rooms: tuple[int, int]
    front: bool = False  # closed exterior door panel, no hole


@dataclasses.dataclass
class Stair:
    """A straight flight climbing along +x from (x0, y0, z0); the last tread is flush with the
    upper floor; ``hall`` is the stairwell rectangle shared by both levels."""

    x0: float
    z0: float
    y0: float
    width: float
    rise: float
    run: float
    steps: int
    hall: Rect

    @property
    def opening(self) -> Rect:
        return (self.x0, self.z0, self.x0 + self.steps * self.run, self.z0 + self.width)


@dataclasses.dataclass
class Level:
    """One storey: floor height (m), rooms and doorways."""

    y: float
    rooms: list[Room]
    doors: list[Door]


# ----------------------------------------------------------------------------- geometry helpers


def _area(r: Rect) -> float:
    return (r[2] - r[0]) * (r[3] - r[1])


def _overlap(a0: float, a1: float, b0: float, b1: float) -> tuple[float, float]:
    return max(a0, b0), min(a1, b1)


def _rects_intersect(a: Rect, b: Rect) -> bool:
    return a[0] < b[2] - EPS and b[0] < a[2] - EPS and a[1] < b[3] - EPS and b[1] < a[3] - EPS


def _subtract(r: Rect, hole: Rect) -> list[Rect]:
    """``r`` minus ``hole`` as up to four rectangles."""
    if not _rects_intersect(r, hole):
        return [r]
    x0, z0, x1, z1 = r
    hx0, hz0, hx1, hz1 = max(hole[0], x0), max(hole[1], z0), min(hole[2], x1), min(hole[3], z1)
    out = [(x0, z0, hx0, z1), (hx1, z0, x1, z1), (hx0, z0, hx1, hz0), (hx0, hz1, hx1, z1)]
    return [q for q in out if q[2] - q[0] > EPS and q[3] - q[1] > EPS]


def _interval_minus(lo: float, hi: float, cuts: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """``[lo, hi]`` minus the union of ``cuts``."""
    pieces = [(lo, hi)]
    for c0, c1 in cuts:
        nxt = []
        for p0, p1 in pieces:
            if c1 <= p0 + EPS or c0 >= p1 - EPS:
                nxt.append((p0, p1))
                continue
            if c0 > p0 + EPS:
                nxt.append((p0, c0))
            if c1 < p1 - EPS:
                nxt.append((c1, p1))
        pieces = nxt
    return pieces


def _edges(r: Rect) -> list[tuple[str, float, float, float, int]]:
    """The four edges of a rectangle as (axis, line c, lo, hi, inward sign)."""
    x0, z0, x1, z1 = r
    return [("x", x0, z0, z1, 1), ("x", x1, z0, z1, -1), ("z", z0, x0, x1, 1), ("z", z1, x0, x1, -1)]


def _shared(a: Rect, b: Rect) -> tuple[str, float, float, float] | None:
    """The boundary segment shared by two touching rectangles, or None."""
    for axis, c, lo, hi, _ in _edges(a):
        for axis2, c2, lo2, hi2, _ in _edges(b):
            if axis == axis2 and abs(c - c2) < EPS:
                s0, s1 = _overlap(lo, hi, lo2, hi2)
                if s1 - s0 > EPS:
                    # only opposite edges touch (a's edge is b's opposite edge)
                    if (axis == "x" and (abs(a[0] - b[2]) < EPS or abs(a[2] - b[0]) < EPS)) or (
                        axis == "z" and (abs(a[1] - b[3]) < EPS or abs(a[3] - b[1]) < EPS)
                    ):
                        return axis, c, s0, s1
    return None


def _room_shared(a: Room, b: Room) -> tuple[str, float, float, float] | None:
    """Longest boundary segment between two rooms."""
    best = None
    for ra in a.rects:
        for rb in b.rects:
            s = _shared(ra, rb)
            if s is not None and (best is None or s[3] - s[2] > best[3] - best[2]):
                best = s
    return best


# ----------------------------------------------------------------------------- layout


@dataclasses.dataclass(frozen=True)
class _Dims:
    """Per-scene dimensions drawn once (m)."""

    width: float  # footprint along x
    depth: float  # footprint along z
    height: float  # ceiling height
    wall: float  # wall thickness
    slab: float


def _door_between(a: Room, ia: int, b: Room, ib: int, dims: _Dims, cfg: HouseConfig,
                  rng: np.random.Generator, seg: tuple[str, float, float, float] | None = None) -> Door | None:
    """A doorway on the longest shared boundary of two rooms, or None when too short."""
    seg = seg if seg is not None else _room_shared(a, b)
    if seg is None:
        return None
    axis, c, s0, s1 = seg
    margin = dims.wall / 2 + 0.1
    avail = s1 - s0 - 2 * margin
    clear = float(rng.uniform(*cfg.door_width_range))
    hole = clear + 2 * JAMB
    if avail < cfg.door_width_range[0] + 2 * JAMB:
        return None
    hole = min(hole, avail)
    start = s0 + margin + float(rng.uniform(0.0, avail - hole))
    return Door(axis, c, start, start + hole, (ia, ib))


def _split_band(lo: float, hi: float, count: int, rng: np.random.Generator, min_w: float = 2.2) -> list[float]:
    """Cut positions splitting ``[lo, hi]`` into ``count`` pieces at least ``min_w`` wide."""
    count = max(1, min(count, int((hi - lo) // min_w)))
    if count <= 1:
        return [lo, hi]
    weights = rng.uniform(0.7, 1.3, count)
    spare = (hi - lo) - count * min_w
    widths = min_w + spare * weights / weights.sum()
    return [lo] + list(lo + np.cumsum(widths))[:-1] + [hi]


def _house_level(level: int, dims: _Dims, zc: float, wc: float, hall: Rect | None, n_levels: int,
                 cfg: HouseConfig, rng: np.random.Generator) -> tuple[list[Room], list[Door]]:
    """Corridor house: a hallway along x, rooms on both sides, optional end room (maybe L)."""
    W, D = dims.width, dims.depth
    ls = hall[2] if hall is not None else 0.0
    end_len = 0.0
    if W >= 9.5 and rng.random() < 0.75:
        options = [e for e in np.linspace(3.2, min(5.5, 0.45 * W), 8) if W - e >= max(4.4, ls + 2.2)]
        if hall is not None and 3.2 <= W - ls <= 6.5:
            options.append(W - ls)
        if options:
            end_len = float(options[int(rng.integers(len(options)))])
    wcx = W - end_len
    target = int(rng.integers(cfg.rooms_range[0], cfg.rooms_range[1] + 1))
    pieces = max(2, target - 1 - (end_len > 0) - (hall is not None))
    south_len, north_len = wcx, max(0.0, wcx - ls)
    n_south = int(np.clip(round(pieces * south_len / max(south_len + north_len, EPS)), 1, max(1, south_len // 2.2)))
    n_north = max(0, min(pieces - n_south, int(north_len // 2.2)))
    if north_len > EPS and n_north == 0:
        n_north = 1
    rooms: list[Room] = [Room("hallway", [(0.0, zc, wcx, zc + wc)], level)]
    cuts = _split_band(0.0, wcx, n_south, rng)
    south = [Room("", [(cuts[i], 0.0, cuts[i + 1], zc)], level) for i in range(len(cuts) - 1)]
    north = []
    if north_len > EPS:
        cuts = _split_band(ls, wcx, n_north, rng)
        north = [Room("", [(cuts[i], zc + wc, cuts[i + 1], D)], level) for i in range(len(cuts) - 1)]
    end = Room("", [(wcx, 0.0, W, D)], level) if end_len > 0 else None
    if end is not None and len(south) >= 2 and rng.random() < cfg.lshape_prob:
        end.rects.append(south.pop().rects[0])
    band = south + north
    # Room types: the end room (or largest) is the living room / master bedroom.
    upper = level > 0
    main_type = "bedroom" if upper else "living_room"
    band.sort(key=lambda r: sum(_area(q) for q in r.rects))
    if end is None:
        band[-1].type = main_type
    else:
        end.type = main_type
    untyped = [r for r in band if not r.type]
    if untyped:
        untyped[0].type = "bathroom"
    if upper or n_levels == 1:
        pool = ["bedroom", "kitchen", "bedroom", "office", "dining_room", "bedroom"] if not upper else \
            ["bedroom", "office", "bedroom", "bathroom", "bedroom"]
    else:
        pool = ["kitchen", "dining_room", "office", "bedroom", "office"]
    if n_levels == 1 and "kitchen" not in pool[:1]:
        pool = ["kitchen"] + [p for p in pool if p != "kitchen"]
    for r, t in zip(untyped[1:][::-1], pool):
        r.type = t
    for r in band:
        r.type = r.type or "bedroom"
    rooms += band
    if end is not None:
        rooms.append(end)
    if hall is not None:
        rooms.append(Room("stairwell", [hall], level))
    doors: list[Door] = []
    corridor = rooms[0]
    for i, r in enumerate(rooms[1:], start=1):
        d = _door_between(corridor, 0, r, i, dims, cfg, rng)
        if d is None and r is end:
            # archway across the corridor end
            m = dims.wall / 2 + 0.02
            d = Door("x", wcx, zc + m, zc + wc - m, (0, i))
        if d is not None:
            doors.append(d)
    # a few extra doors between neighbouring non-bathroom rooms
    for i in range(1, len(rooms)):
        for j in range(i + 1, len(rooms)):
            a, b = rooms[i], rooms[j]
            if "bathroom" in (a.type, b.type) or "stairwell" in (a.type, b.type):
                continue
            if rng.random() < 0.25:
                d = _door_between(a, i, b, j, dims, cfg, rng)
                if d is not None:
                    doors.append(d)
    if level == 0:
        m = dims.wall / 2 + 0.08
        clear = min(float(rng.uniform(*cfg.door_width_range)), wc - 2 * m - 2 * JAMB)
        mid = zc + wc / 2
        doors.append(Door("x", 0.0, mid - clear / 2 - JAMB, mid + clear / 2 + JAMB, (0, -1), front=True))
    return rooms, doors


def _bsp(W: float, D: float, count: int, rng: np.random.Generator, min_side: float = 2.4) -> list[Rect]:
    """Split the footprint into ``count`` rectangles by recursive binary partition."""
    rects: list[Rect] = [(0.0, 0.0, W, D)]
    while len(rects) < count:
        order = sorted(range(len(rects)), key=lambda i: -_area(rects[i]))
        for i in order:
            x0, z0, x1, z1 = rects[i]
            along_x = (x1 - x0) >= (z1 - z0)
            length = (x1 - x0) if along_x else (z1 - z0)
            if length >= 2 * min_side:
                f = float(rng.uniform(max(0.35, min_side / length), min(0.65, 1 - min_side / length)))
                cut = (x0 if along_x else z0) + f * length
                a, b = ((x0, z0, cut, z1), (cut, z0, x1, z1)) if along_x else ((x0, z0, x1, cut), (x0, cut, x1, z1))
                rects[i:i + 1] = [a, b]
                break
        else:
            break
    return rects


def _apartment_level(dims: _Dims, cfg: HouseConfig, rng: np.random.Generator) -> tuple[list[Room], list[Door]]:
    """Apartment: BSP rooms joined by a spanning tree of doors; the largest is the living room."""
    target = int(rng.integers(cfg.rooms_range[0], cfg.rooms_range[1] + 1))
    rects = _bsp(dims.width, dims.depth, target + (1 if rng.random() < cfg.lshape_prob else 0), rng)
    rooms = [Room("", [r], 0) for r in rects]
    if len(rooms) > target:  # merge one pair into an L-shape (or a larger rectangle)
        pairs = [(i, j) for i in range(len(rooms)) for j in range(i + 1, len(rooms))
                 if (s := _room_shared(rooms[i], rooms[j])) is not None and s[3] - s[2] >= 1.6]
        if pairs:
            i, j = pairs[int(rng.integers(len(pairs)))]
            rooms[i].rects += rooms[j].rects
            rooms.pop(j)
    areas = [sum(_area(q) for q in r.rects) for r in rooms]
    order = list(np.argsort(areas))
    rooms[order[-1]].type = "living_room"
    rooms[order[0]].type = "bathroom"
    pool = ["kitchen", "bedroom", "bedroom", "office", "dining_room", "bedroom", "office", "bedroom"]
    for k, i in enumerate(order[1:-1][::-1]):
        rooms[i].type = pool[k % len(pool)]
    # spanning tree from the living room; bathrooms are leaves
    live = int(order[-1])
    doors: list[Door] = []
    connected, frontier = {live}, [live]
    while frontier:
        i = frontier.pop(0)
        nbrs = [j for j in rng.permutation(len(rooms)) if j not in connected]
        for j in nbrs:
            d = _door_between(rooms[i], i, rooms[int(j)], int(j), dims, cfg, rng)
            if d is not None:
                doors.append(d)
                connected.add(int(j))
                if rooms[int(j)].type != "bathroom":
                    frontier.append(int(j))
    for j in range(len(rooms)):  # unreachable rooms are merged into a neighbour
        if j in connected:
            continue
        for i in sorted(connected):
            if _room_shared(rooms[i], rooms[j]) is not None and rooms[i].type != "bathroom":
                rooms[i].rects += rooms[j].rects
                rooms[j].rects = []
                break
    keep = [k for k, r in enumerate(rooms) if r.rects]
    remap = {old: new for new, old in enumerate(keep)}
    rooms = [rooms[k] for k in keep]
    doors = [dataclasses.replace(d, rooms=(remap[d.rooms[0]], remap[d.rooms[1]])) for d in doors
             if d.rooms[0] in remap and d.rooms[1] in remap]
    # a front door on an exterior wall of the living room
    liv = remap[live]
    for r in rooms[liv].rects:
        for axis, c, lo, hi, _ in _edges(r):
            on_boundary = abs(c) < EPS or abs(c - (dims.width if axis == "x" else dims.depth)) < EPS
            if on_boundary and hi - lo >= 1.6:
                mid = float(rng.uniform(lo + 0.75, hi - 0.75))
                doors.append(Door(axis, c, mid - 0.5, mid + 0.5, (liv, -1), front=True))
                return rooms, doors
    return rooms, doors


# ----------------------------------------------------------------------------- mesh assembly


@dataclasses.dataclass
class _RoomState:
    """Per-room build state: paint, wall footprints, occupancy grid for furniture."""

    room: Room
    wall_rgb: Color
    walls: list[Rect]
    grid: "RoomGrid | None" = None


class RoomGrid:
    """Occupancy of a room's floor on a ``CELL`` grid (world x, z; m)."""

    def __init__(self, rects: list[Rect], walls: list[Rect]) -> None:
        xs = [r[0] for r in rects] + [r[2] for r in rects]
        zs = [r[1] for r in rects] + [r[3] for r in rects]
        self.x0, self.z0 = min(xs), min(zs)
        self.nx = int(math.ceil((max(xs) - self.x0) / CELL))
        self.nz = int(math.ceil((max(zs) - self.z0) / CELL))
        self.free = np.zeros((self.nx, self.nz), bool)
        self.reserved = np.zeros_like(self.free)
        self.tall_block = np.zeros_like(self.free)
        self.seeds: list[tuple[int, int]] = []
        for r in rects:
            self.free[self._slice(r, inner=True)] = True
        for w in walls:
            self.free[self._slice(w, inner=True)] = False

    def _slice(self, r: Rect, inner: bool = False) -> tuple[slice, slice]:
        """Cells overlapping ``r`` (``inner``: only cells whose centres lie inside ``r``)."""
        a = ((r[0] - self.x0) / CELL, (r[1] - self.z0) / CELL, (r[2] - self.x0) / CELL, (r[3] - self.z0) / CELL)
        if inner:
            i0, j0 = math.ceil(a[0] - 0.5 - 1e-6), math.ceil(a[1] - 0.5 - 1e-6)
            i1, j1 = math.floor(a[2] - 0.5 + 1e-6) + 1, math.floor(a[3] - 0.5 + 1e-6) + 1
        else:
            i0, j0 = math.floor(a[0] + 1e-6), math.floor(a[1] + 1e-6)
            i1, j1 = math.ceil(a[2] - 1e-6), math.ceil(a[3] - 1e-6)
        return slice(max(i0, 0), max(min(i1, self.nx), 0)), slice(max(j0, 0), max(min(j1, self.nz), 0))

    def inside(self, r: Rect) -> bool:
        """True when ``r`` lies within the grid's extent."""
        return (r[0] >= self.x0 - 1e-6 and r[1] >= self.z0 - 1e-6 and r[2] <= self.x0 + self.nx * CELL + 1e-6
                and r[3] <= self.z0 + self.nz * CELL + 1e-6)

    def world(self, i: int, j: int) -> tuple[float, float]:
        return self.x0 + (i + 0.5) * CELL, self.z0 + (j + 0.5) * CELL

    def cell(self, x: float, z: float) -> tuple[int, int]:
        return int(np.clip((x - self.x0) // CELL, 0, self.nx - 1)), int(np.clip((z - self.z0) // CELL, 0, self.nz - 1))

    def fits(self, r: Rect, tall: bool = False) -> bool:
        """True when every cell under ``r`` is free floor, outside door zones (and, for tall
        items, away from windows)."""
        if not self.inside(r):
            return False
        s = self._slice(r, inner=True)
        if s[0].stop <= s[0].start or s[1].stop <= s[1].start:
            return False
        return bool(self.free[s].all() and not self.reserved[s].any() and (not tall or not self.tall_block[s].any()))

    def walkable(self, clearance: float, extra: Rect | None = None) -> tuple[np.ndarray, int]:
        """Labelled free space eroded by ``clearance``; returns (labels, label of the seeds or 0)."""
        free = self.free.copy()
        if extra is not None:
            free[self._slice(extra)] = False
        rad = max(1, int(round(clearance / CELL)))
        yy, xx = np.mgrid[-rad:rad + 1, -rad:rad + 1]
        eroded = ndimage.binary_erosion(free, structure=(xx**2 + yy**2) <= rad * rad, border_value=0)
        labels, _ = ndimage.label(eroded)
        seed_labels = {int(labels[s]) for s in self.seeds}
        if len(seed_labels) != 1 or 0 in seed_labels:
            return labels, 0
        return labels, seed_labels.pop()

    def keeps_connected(self, r: Rect, clearance: float) -> bool:
        """True when occupying ``r`` keeps all door seeds in one walkable component holding
        nearly all of the walkable space."""
        labels, lab = self.walkable(clearance, r)
        if not self.seeds:
            return True
        if lab == 0:
            return False
        total = int((labels > 0).sum())
        return int((labels == lab).sum()) >= 0.9 * total

    def occupy(self, r: Rect) -> None:
        self.free[self._slice(r)] = False

    def seed_point(self, clearance: float) -> tuple[float, float] | None:
        """The most open cell of the seeds' walkable component (world x, z)."""
        labels, lab = self.walkable(clearance)
        mask = labels == lab if lab else labels > 0
        if not mask.any():
            mask = self.free
            if not mask.any():
                return None
        dist = ndimage.distance_transform_edt(mask)
        i, j = np.unravel_index(int(np.argmax(dist)), dist.shape)
        return self.world(int(i), int(j))


def _wall_pieces(room: Room, level_rooms: list[Room], dims: _Dims) -> list[tuple[str, float, float, float, int, bool]]:
    """Wall pieces of a room: (axis, c, lo, hi, inward sign, exterior) with ends extended by t/2."""
    out = []
    half = dims.wall / 2
    for r in room.rects:
        for axis, c, lo, hi, sign in _edges(r):
            cuts = []
            for q in room.rects:
                if q is r:
                    continue
                s = _shared(r, q)
                if s is not None and s[0] == axis and abs(s[1] - c) < EPS:
                    cuts.append((s[2], s[3]))
            limit = dims.width if axis == "x" else dims.depth
            exterior = abs(c) < EPS or abs(c - limit) < EPS
            for p0, p1 in _interval_minus(lo, hi, cuts):
                out.append((axis, c, max(p0 - half, -half), min(p1 + half, (dims.depth if axis == "x" else dims.width) + half),
                            sign, exterior))
    return out


def _box_on_line(b: MeshBuilder, axis: str, c0: float, c1: float, lo: float, hi: float, y0: float, y1: float,
                 cat: str, col: Color, room: int, off: tuple[float, float]) -> Rect:
    """Box spanning ``[c0, c1]`` across a wall line and ``[lo, hi]`` along it; returns its world
    footprint. ``off`` is the footprint offset (ox, oz) of the house."""
    ox, oz = off
    if axis == "x":
        r = (ox + min(c0, c1), oz + lo, ox + max(c0, c1), oz + hi)
    else:
        r = (ox + lo, oz + min(c0, c1), ox + hi, oz + max(c0, c1))
    b.add_box((r[0], y0, r[1]), (r[2], y1, r[3]), cat, col, room)
    return r


def _build_walls(b: MeshBuilder, lvl: Level, states: list[_RoomState], dims: _Dims, top: float, cfg: HouseConfig,
                 off: tuple[float, float], rng: np.random.Generator, ext_rgb: Color) -> None:
    """Half-walls of every room, with door holes, lintels, frames, thresholds and windows."""
    half = dims.wall / 2
    yb, yt = lvl.y - dims.slab, top
    ydoor = lvl.y + cfg.door_height
    for st in states:
        room = st.room
        for axis, c, lo, hi, sign, exterior in _wall_pieces(room, lvl.rooms, dims):
            holes = [(d.lo, d.hi) for d in lvl.doors if d.axis == axis and abs(d.c - c) < EPS and not d.front
                     and d.hi > lo and d.lo < hi]
            inner = (c, c + sign * half)
            st.walls.append(_footprint(axis, inner, lo, hi, off))
            for p0, p1 in _interval_minus(lo, hi, holes):
                _box_on_line(b, axis, *inner, p0, p1, yb, yt, "wall", st.wall_rgb, room.index, off)
                if exterior:
                    _box_on_line(b, axis, c, c - sign * half, p0, p1, yb, yt, "wall", ext_rgb, -1, off)
            for h0, h1 in holes:
                a0, a1 = max(h0, lo), min(h1, hi)
                _box_on_line(b, axis, *inner, a0, a1, ydoor, yt, "wall", st.wall_rgb, room.index, off)
            if exterior and room.type not in ("hallway", "stairwell"):
                _windows(b, axis, c, sign, lo + half, hi - half, lvl, st, dims, off, rng, holes)
    frame_rgb = instance_color("door_frame", rng, 0.03)
    for d in lvl.doors:
        if d.front:
            _front_door(b, d, lvl, states, dims, cfg, off, rng, frame_rgb)
            continue
        across = (d.c - half - 0.015, d.c + half + 0.015)
        _box_on_line(b, d.axis, d.c - half - 0.02, d.c + half + 0.02, d.lo, d.hi, lvl.y, lvl.y + 0.02, "threshold",
                     instance_color("threshold", rng), -1, off)
        _box_on_line(b, d.axis, *across, d.lo, d.lo + JAMB, lvl.y, ydoor, "door_frame", frame_rgb, -1, off)
        _box_on_line(b, d.axis, *across, d.hi - JAMB, d.hi, lvl.y, ydoor, "door_frame", frame_rgb, -1, off)
        _box_on_line(b, d.axis, *across, d.lo, d.hi, ydoor - 0.05, ydoor, "door_frame", frame_rgb, -1, off)


def _footprint(axis: str, across: tuple[float, float], lo: float, hi: float, off: tuple[float, float]) -> Rect:
    ox, oz = off
    c0, c1 = min(across), max(across)
    return (ox + c0, oz + lo, ox + c1, oz + hi) if axis == "x" else (ox + lo, oz + c0, ox + hi, oz + c1)


def _windows(b: MeshBuilder, axis: str, c: float, sign: int, lo: float, hi: float, lvl: Level, st: _RoomState,
             dims: _Dims, off: tuple[float, float], rng: np.random.Generator, holes: list[tuple[float, float]]) -> None:
    """Glazed window panels (no hole) on the inner face of an exterior wall piece."""
    fronts = [(d.lo - 0.3, d.hi + 0.3) for d in lvl.doors if d.front and d.axis == axis and abs(d.c - c) < EPS]
    for p0, p1 in _interval_minus(lo + 0.3, hi - 0.3, fronts + holes):
        if p1 - p0 < 1.0 or rng.random() > 0.75:
            continue
        ww = float(rng.uniform(0.8, min(1.8, p1 - p0)))
        w0 = float(rng.uniform(p0, p1 - ww))
        face = c + sign * dims.wall / 2
        y0, y1 = lvl.y + 0.9, lvl.y + min(2.1, dims.height - 0.2)
        glass = jitter((170, 205, 232), rng, 0.04)
        frame = (236, 236, 232)
        _box_on_line(b, axis, face, face + sign * 0.02, w0, w0 + ww, y0, y1, "window", glass, st.room.index, off)
        for a0, a1, b0, b1 in ((w0 - 0.05, w0, y0 - 0.05, y1 + 0.05), (w0 + ww, w0 + ww + 0.05, y0 - 0.05, y1 + 0.05),
                               (w0, w0 + ww, y0 - 0.05, y0), (w0, w0 + ww, y1, y1 + 0.05),
                               (w0 + ww / 2 - 0.02, w0 + ww / 2 + 0.02, y0, y1)):
            _box_on_line(b, axis, face, face + sign * 0.04, a0, a1, b0, b1, "window", frame, st.room.index, off)
        if st.grid is not None:
            st.grid.tall_block[st.grid._slice(_footprint(axis, (face, face + sign * 0.7), w0 - 0.1, w0 + ww + 0.1, off))] = True


def _front_door(b: MeshBuilder, d: Door, lvl: Level, states: list[_RoomState], dims: _Dims, cfg: HouseConfig,
                off: tuple[float, float], rng: np.random.Generator, frame_rgb: Color) -> None:
    """A closed exterior door: panel, frame and handle on the inner wall face."""
    room = d.rooms[0]
    sign = 1 if abs(d.c) < EPS else -1
    face = d.c + sign * dims.wall / 2
    ydoor = lvl.y + cfg.door_height
    idx = states[room].room.index
    _box_on_line(b, d.axis, face, face + sign * 0.05, d.lo, d.lo + JAMB, lvl.y, ydoor, "door_frame", frame_rgb, idx, off)
    _box_on_line(b, d.axis, face, face + sign * 0.05, d.hi - JAMB, d.hi, lvl.y, ydoor, "door_frame", frame_rgb, idx, off)
    _box_on_line(b, d.axis, face, face + sign * 0.05, d.lo, d.hi, ydoor - JAMB, ydoor, "door_frame", frame_rgb, idx, off)
    _box_on_line(b, d.axis, face, face + sign * 0.035, d.lo + JAMB, d.hi - JAMB, lvl.y + 0.01, ydoor - JAMB, "door",
                 instance_color("door", rng), idx, off)
    _box_on_line(b, d.axis, face + sign * 0.035, face + sign * 0.09, d.hi - JAMB - 0.12, d.hi - JAMB - 0.06,
                 lvl.y + 0.98, lvl.y + 1.04, "door", (190, 190, 196), idx, off)


def _door_zone(d: Door, room_sign: int, dims: _Dims, depth: float, off: tuple[float, float]) -> Rect:
    """Footprint (world) of the clear zone in front of a doorway on one side."""
    face = d.c + room_sign * dims.wall / 2
    return _footprint(d.axis, (face, face + room_sign * depth), d.lo - 0.1, d.hi + 0.1, off)


def _door_side(d: Door, room: Room) -> int:
    """+1 when the room lies on the +axis side of the door line, else -1."""
    mid = (d.lo + d.hi) / 2
    for r in room.rects:
        if d.axis == "x" and r[1] - EPS <= mid <= r[3] + EPS:
            if abs(r[0] - d.c) < EPS:
                return 1
            if abs(r[2] - d.c) < EPS:
                return -1
        if d.axis == "z" and r[0] - EPS <= mid <= r[2] + EPS:
            if abs(r[1] - d.c) < EPS:
                return 1
            if abs(r[3] - d.c) < EPS:
                return -1
    return 1


def _shift(r: Rect, off: tuple[float, float]) -> Rect:
    return (r[0] + off[0], r[1] + off[1], r[2] + off[0], r[3] + off[1])


# ----------------------------------------------------------------------------- furniture placement


def _wall_faces(st: _RoomState, lvl: Level, dims: _Dims, off: tuple[float, float]) -> list[tuple[str, float, float, float, int]]:
    """Inner wall faces (world): (axis, face coordinate, lo, hi, facing of an item against it)."""
    out = []
    half = dims.wall / 2
    for axis, c, lo, hi, sign, _ in _wall_pieces(st.room, lvl.rooms, dims):
        o_line, o_along = (off[0], off[1]) if axis == "x" else (off[1], off[0])
        face = c + o_line + sign * half
        facing = (1 if sign > 0 else 3) if axis == "x" else (0 if sign > 0 else 2)
        out.append((axis, face, lo + o_along + 2 * half, hi + o_along - 2 * half, facing))
    return out


def _wall_frame(face: tuple[str, float, float, float, int], pos: float, w: float, d: float, y: float,
                room: int, gap: float = 0.01) -> fu.Frame:
    """Frame of an item of width ``w``, depth ``d`` with its back against a wall face at
    ``pos`` along it."""
    axis, c, _, _, facing = face
    s = 1 if facing in (0, 1) else -1
    a0, a1 = sorted((c + s * gap, c + s * (gap + d)))
    if axis == "x":
        return fu.Frame(a0, pos, a1, pos + w, facing, y, room)
    return fu.Frame(pos, a0, pos + w, a1, facing, y, room)


def _frame_rect(f: fu.Frame) -> Rect:
    return (f.x0, f.z0, f.x1, f.z1)


class _Placer:
    """Places furniture groups in one room without blocking doorways or walkways."""

    def __init__(self, st: _RoomState, lvl: Level, dims: _Dims, cfg: HouseConfig, off: tuple[float, float],
                 b: MeshBuilder, rng: np.random.Generator) -> None:
        self.st, self.grid, self.lvl, self.cfg, self.b, self.rng = st, st.grid, lvl, cfg, b, rng
        self.faces = [f for f in _wall_faces(st, lvl, dims, off) if f[3] - f[2] > 0.3]
        self.main = max(st.room.rects, key=_area)
        self.off = off
        self.placed: list[tuple[str, fu.Frame]] = []

    def try_frame(self, f: fu.Frame, tall: bool, margin: float = 0.0) -> bool:
        r = _frame_rect(f)
        grown = (r[0] - margin, r[1] - margin, r[2] + margin, r[3] + margin)
        return self.grid.fits(grown if margin else r, tall) and self.grid.keeps_connected(r, self.cfg.walk_clearance)

    def commit(self, f: fu.Frame, draw, kind: str) -> None:
        self.grid.occupy(_frame_rect(f))
        draw(f, self.b, self.rng)
        self.placed.append((kind, f))

    def against_wall(self, kind: str, w: float, d: float, draw, tall: bool = False, tries: int = 12,
                     face_filter=None) -> fu.Frame | None:
        """Put a group of footprint (w, d) with its back on a random wall face."""
        faces = [f for f in self.faces if f[3] - f[2] >= w + 0.02 and (face_filter is None or face_filter(f))]
        if not faces:
            return None
        for _ in range(tries):
            face = faces[int(self.rng.integers(len(faces)))]
            pos = float(self.rng.uniform(face[2] + 0.01, face[3] - w - 0.01))
            f = _wall_frame(face, pos, w, d, self.lvl.y, self.st.room.index)
            if self.try_frame(f, tall):
                self.commit(f, draw, kind)
                return f
        return None

    def centred(self, kind: str, w: float, d: float, draw, tries: int = 10, solid: bool = True) -> fu.Frame | None:
        """Put a free-standing group of footprint (w, d) near the middle of the main rectangle."""
        x0, z0, x1, z1 = _shift(self.main, self.off)
        for _ in range(tries):
            facing = int(self.rng.integers(4))
            ww, dd = (w, d) if facing % 2 == 0 else (d, w)
            if ww > x1 - x0 - 0.4 or dd > z1 - z0 - 0.4:
                continue
            cx = float(self.rng.uniform(x0 + ww / 2 + 0.2, x1 - ww / 2 - 0.2))
            cz = float(self.rng.uniform(z0 + dd / 2 + 0.2, z1 - dd / 2 - 0.2))
            cx = 0.5 * cx + 0.25 * (x0 + x1)
            cz = 0.5 * cz + 0.25 * (z0 + z1)
            f = fu.Frame(cx - ww / 2, cz - dd / 2, cx + ww / 2, cz + dd / 2, facing, self.lvl.y, self.st.room.index)
            if not solid:
                if self.grid.fits(_frame_rect(f)):
                    draw(f, self.b, self.rng)
                    return f
                continue
            if self.try_frame(f, False, margin=0.0):
                self.commit(f, draw, kind)
                return f
        return None


def _sub(f: fu.Frame, u0: float, u1: float, v0: float, v1: float, turn: int = 0) -> fu.Frame:
    """A sub-frame over local ``[u0,u1] x [v0,v1]`` of ``f``, its front turned by ``turn``
    quarter turns clockwise-in-index (0 = same facing, 2 = facing back toward v = 0)."""
    xa, za = f.to_world(u0, v0)
    xb, zb = f.to_world(u1, v1)
    return fu.Frame(min(xa, xb), min(za, zb), max(xa, xb), max(za, zb), (f.facing + turn) % 4, f.y, f.room)


def _draw_bed_group(ns_w: float, bed_w: float, single: bool):
    def draw(f: fu.Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
        fu.bed(_sub(f, ns_w + 0.03, ns_w + 0.03 + bed_w, 0, f.d), b, rng)
        fu.nightstand(_sub(f, 0, ns_w, 0, 0.42), b, rng)
        if not single:
            fu.nightstand(_sub(f, f.w - ns_w, f.w, 0, 0.42), b, rng)
    return draw


def _draw_sofa_group(sofa_d: float, ct: tuple[float, float]):
    def draw(f: fu.Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
        fu.sofa(_sub(f, 0, f.w, 0, sofa_d), b, rng)
        cw, cd = ct
        u0 = (f.w - cw) / 2
        fu.rug(_sub(f, max(0.0, u0 - 0.4), min(f.w, u0 + cw + 0.4), sofa_d - 0.15, f.d + 0.3), b, rng)
        fu.coffee_table(_sub(f, u0, u0 + cw, f.d - cd, f.d), b, rng)
    return draw


def _draw_desk_group(desk_d: float):
    def draw(f: fu.Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
        fu.desk(_sub(f, 0, f.w, 0, desk_d), b, rng)
        u = f.w / 2 - 0.23
        fu.chair(_sub(f, u, u + 0.46, f.d - 0.48, f.d, turn=2), b, rng)
    return draw


def _draw_dining_group(tw: float, td: float, side_chairs: int, end_chairs: bool):
    def draw(f: fu.Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
        cd = 0.45
        ue = cd if end_chairs else 0.0
        fu.table(_sub(f, ue, ue + tw, cd, cd + td), b, rng)
        col = instance_color("chair", rng)
        step = tw / side_chairs
        for k in range(side_chairs):
            u = ue + k * step + (step - 0.44) / 2
            fu.chair(_sub(f, u, u + 0.44, 0, cd), b, rng, col)
            fu.chair(_sub(f, u, u + 0.44, f.d - cd, f.d, turn=2), b, rng, col)
        if end_chairs:
            v = cd + td / 2 - 0.22
            fu.chair(_sub(f, 0, cd, v, v + 0.44, turn=1), b, rng, col)
            fu.chair(_sub(f, f.w - cd, f.w, v, v + 0.44, turn=3), b, rng, col)
    return draw


def _draw_kitchen_run(cw: float, fw: float):
    def draw(f: fu.Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
        fu.counter(_sub(f, 0, cw, 0, 0.6), b, rng)
        fu.fridge(_sub(f, cw + 0.03, cw + 0.03 + fw, 0, f.d), b, rng)
    return draw


def _item(kind: str):
    return lambda f, b, rng: fu.build_item(kind, f, b, rng)


def _furnish(p: _Placer, rtype: str, density: float) -> None:
    """Furniture recipe per room type: required groups first, then optional clutter."""
    rng = p.rng

    def maybe(prob: float) -> bool:
        return rng.random() < min(1.0, prob * density)

    def wall(kind: str, tall: bool = False) -> fu.Frame | None:
        w, d = fu.sample_size(kind, rng)
        return p.against_wall(kind, w, d, _item(kind), tall)

    if rtype == "bedroom":
        single = rng.random() < 0.35
        bw, bd = fu.sample_size("single_bed" if single else "bed", rng)
        ns = 0.45
        total = bw + 2 * (ns + 0.03) - (ns + 0.03 if single else 0)
        p.against_wall("bed", total, bd, _draw_bed_group(ns, bw, single))
        wall("wardrobe", tall=True)
        if maybe(0.5):
            wall("dresser")
        if maybe(0.35):
            w, d = fu.sample_size("desk", rng)
            p.against_wall("desk", w, d + 0.4, _draw_desk_group(d))
    elif rtype == "living_room":
        sw, sd = fu.sample_size("sofa", rng)
        cw, cd = fu.sample_size("coffee_table", rng)
        sofa = p.against_wall("sofa", sw, sd + 0.45 + cd, _draw_sofa_group(sd, (cw, cd)))
        w, d = fu.sample_size("tv_stand", rng)
        opposite = None
        if sofa is not None:
            opposite = lambda face, fac=sofa.facing: face[4] == (fac + 2) % 4  # noqa: E731
        if p.against_wall("tv_stand", w, d, _item("tv_stand"), tall=True, face_filter=opposite) is None:
            p.against_wall("tv_stand", w, d, _item("tv_stand"), tall=True)
        if maybe(0.6):
            wall("armchair")
        if maybe(0.6):
            wall("bookshelf", tall=True)
        if maybe(0.4):
            wall("cabinet")
    elif rtype == "kitchen":
        cw, _ = fu.sample_size("counter", rng)
        fw, fd = fu.sample_size("fridge", rng)
        placed = None
        for c in (cw, cw * 0.75, 1.5):
            placed = p.against_wall("counter", c + 0.03 + fw, max(fd, 0.63), _draw_kitchen_run(c, fw), tall=True)
            if placed is not None:
                break
        if _area(p.main) > 9.0 and maybe(0.7):
            tw, td = fu.sample_size("side_table", rng)
            p.centred("dining_table", tw, td + 0.9, _draw_dining_group(tw, td, 1, False))
        if maybe(0.4):
            wall("cabinet")
    elif rtype == "dining_room":
        tw, td = fu.sample_size("dining_table", rng)
        n = max(1, int(tw // 0.6))
        if p.centred("dining_table", tw + 0.9, td + 0.9, _draw_dining_group(tw, td, n, True)) is None:
            p.centred("dining_table", tw, td + 0.9, _draw_dining_group(tw, td, n, False))
        wall("cabinet")
        if maybe(0.4):
            wall("bookshelf", tall=True)
    elif rtype == "bathroom":
        wall("toilet")
        wall("sink", tall=True)
        if _area(p.main) > 4.5:
            wall("bathtub")
        if maybe(0.3):
            wall("cabinet")
    elif rtype == "office":
        w, d = fu.sample_size("desk", rng)
        p.against_wall("desk", w, d + 0.4, _draw_desk_group(d))
        wall("bookshelf", tall=True)
        if maybe(0.5):
            wall("bookshelf", tall=True)
        if maybe(0.4):
            wall("armchair")
    elif rtype == "hallway":
        if maybe(0.5):
            w, _ = fu.sample_size("cabinet", rng)
            p.against_wall("cabinet", w, 0.32, _item("cabinet"))
    # clutter common to most rooms
    if rtype != "stairwell":
        for _ in range(int(rng.poisson(1.2 * density))):
            wall("plant")
        if rtype in ("living_room", "bedroom", "office") and maybe(0.5):
            wall("floor_lamp")
        for _ in range(int(rng.poisson(0.5 * density))):
            w, d = fu.sample_size("box", rng)
            p.against_wall("box", w, d, _item("box"))
        if rtype in ("bedroom", "office", "dining_room") and maybe(0.5):
            w, d = rng.uniform(1.2, 2.2), rng.uniform(0.9, 1.6)
            p.centred("rug", float(w), float(d), _item("rug"), solid=False)
        if rtype == "hallway" and maybe(0.4):
            x0, z0, x1, z1 = _shift(p.main, p.off)
            long_x = x1 - x0 > z1 - z0
            if long_x and x1 - x0 > 3:
                cz = (z0 + z1) / 2
                f = fu.Frame(x0 + 1.0, cz - 0.35, min(x1 - 1.0, x0 + 4.0), cz + 0.35, 0, p.lvl.y, p.st.room.index)
                if f.x1 - f.x0 > 1.0:
                    fu.rug(f, p.b, rng)


# ----------------------------------------------------------------------------- ramp and platform


def _raised_area(p: _Placer, cfg: HouseConfig, with_ramp: bool) -> dict | None:
    """A raised platform against a wall, with a ramp up to it (``with_ramp``) or without
    (an edge too high to climb). Returns metadata or None when nothing fits."""
    rng, b = p.rng, p.b
    y = p.lvl.y
    for attempt in range(40):
        if not p.faces:
            return None
        face = p.faces[int(rng.integers(len(p.faces)))]
        length = face[3] - face[2]
        if with_ramp:
            shrink = attempt / 40.0  # later attempts try smaller layouts
            h = float(rng.uniform(*cfg.ramp_rise_range))
            lo_len = max(cfg.ramp_length_range[0], h / math.tan(math.radians(20.0)))
            lr = float(rng.uniform(lo_len, max(lo_len, cfg.ramp_length_range[1] - shrink * 2.0)))
            rw = float(rng.uniform(1.0, 1.3))
            pw = float(rng.uniform(1.3, 2.2 - 0.8 * shrink))
            pd = float(rng.uniform(max(rw, 1.2), max(rw, 1.2) + 0.8 * (1 - shrink)))
            beside = rng.random() < 0.5
            gw = pw + lr + APPROACH if beside else max(pw, rw)
            gd = pd if beside else pd + lr + APPROACH
        else:
            h = float(rng.uniform(0.3, 0.45))
            pw, pd = float(rng.uniform(1.2, 2.0)), float(rng.uniform(0.9, 1.5))
            gw, gd, lr, rw, beside = pw, pd, 0.0, 0.0, False
        if length < gw + 0.1:
            continue
        pos = float(rng.uniform(face[2] + 0.02, face[3] - gw - 0.02))
        g = _wall_frame(face, pos, gw, gd, y, p.st.room.index, gap=0.0)
        if not p.try_frame(g, False):
            continue
        p.grid.occupy(_frame_rect(g))
        flip = beside and rng.random() < 0.5  # ramp on the left or right of the platform
        pu0 = lr + APPROACH if flip else 0.0
        plat = _sub(g, pu0, pu0 + pw, 0, pd)
        b.add_box((plat.x0, y, plat.z0), (plat.x1, y + h, plat.z1), "platform", instance_color("platform", rng),
                  p.st.room.index)
        meta = {"platform_bounds": [[plat.x0, y, plat.z0], [plat.x1, y + h, plat.z1]], "rise": h}
        if not with_ramp:
            return meta
        if beside:
            ru0 = APPROACH if flip else pw
            ramp = _sub(g, ru0, ru0 + lr, 0, rw)
            up_local = 1 if flip else 3  # toward the platform: +u when flipped, -u otherwise
        else:
            u0 = float(rng.uniform(0, pw - rw)) if pw > rw else 0.0
            ramp = _sub(g, u0, u0 + rw, pd, pd + lr)
            up_local = 2  # toward the wall (-v)
        world_up = (g.facing + up_local) % 4  # facing index of the ascent direction
        up = {1: 0, 0: 1, 3: 2, 2: 3}[world_up]  # facing index -> add_wedge direction code
        b.add_wedge((ramp.x0, ramp.z0), (ramp.x1, ramp.z1), y, h, up, "ramp", instance_color("ramp", rng),
                    p.st.room.index)
        dirs = {0: [1.0, 0.0, 0.0], 1: [0.0, 0.0, 1.0], 2: [-1.0, 0.0, 0.0], 3: [0.0, 0.0, -1.0]}
        meta.update({
            "bounds": [[ramp.x0, y, ramp.z0], [ramp.x1, y + h, ramp.z1]], "length": lr, "width": rw,
            "direction": dirs[up], "slope_deg": math.degrees(math.atan2(h, lr)), "level": p.lvl.rooms[0].level,
        })
        return meta
    return None


# ----------------------------------------------------------------------------- top level


def _dims(rng: np.random.Generator, cfg: HouseConfig, min_width: float) -> _Dims:
    area = float(rng.uniform(*cfg.area_range))
    for _ in range(50):
        aspect = float(rng.uniform(1.15, 1.9))
        w = math.sqrt(area * aspect)
        d = area / w
        if min_width <= w <= cfg.max_extent and 6.6 <= d <= cfg.max_extent:
            break
    w = float(np.clip(w, min_width, cfg.max_extent))
    d = float(np.clip(area / w, 6.6, cfg.max_extent))
    return _Dims(round(w, 3), round(d, 3), float(rng.uniform(*cfg.ceiling_height_range)),
                 float(rng.uniform(*cfg.wall_thickness_range)), cfg.slab_thickness)


def _stair(rng: np.random.Generator, cfg: HouseConfig, dims: _Dims, zc: float, wc: float) -> Stair:
    """The flight along the north exterior wall of the stairwell at the west end."""
    total = dims.height + dims.slab
    steps = int(math.ceil(total / cfg.stair_rise_max - 1e-9))
    rise = total / steps
    run = float(rng.uniform(*cfg.stair_run_range))
    width = float(rng.uniform(*cfg.stair_width_range))
    half = dims.wall / 2
    bottom, landing = float(rng.uniform(0.9, 1.2)), float(rng.uniform(1.1, 1.4))
    length = half + bottom + steps * run + landing + half
    hall = (0.0, zc + wc, round(length, 4), dims.depth)
    return Stair(half + bottom, dims.depth - half - width, 0.0, width, rise, run, steps, hall)


def _house_plan(rng: np.random.Generator, cfg: HouseConfig, has_stairs: bool) -> tuple[_Dims, float, float, Stair | None]:
    """Footprint, corridor position/width and the stair (if any) shared by all levels."""
    stair_len = 0.3 + 1.2 + 16 * cfg.stair_run_range[1] + 1.4
    dims = _dims(rng, cfg, stair_len + 2.6 if has_stairs else 7.0)
    wc = float(rng.uniform(*cfg.corridor_width_range))
    north_min = (cfg.stair_width_range[1] + 1.35 + dims.wall) if has_stairs else 2.4
    lo, hi = 2.4, dims.depth - wc - north_min
    zc = float(rng.uniform(lo, max(lo, hi)))
    stair = _stair(rng, cfg, dims, zc, wc) if has_stairs else None
    return dims, zc, wc, stair


def generate_house(seed: int, config: HouseConfig | None = None) -> tuple[SceneMesh, dict]:
    """A procedural house or apartment; returns the mesh and metadata (see module docstring).

    Metadata: ``levels`` (floor heights y, m), ``has_stairs``, ``has_ramp``, ``stairs`` and
    ``ramps`` (bounds ``[[x0,y0,z0],[x1,y1,z1]]`` plus rise/run/direction), ``platforms``,
    ``rooms`` (type, level, bounds, rects, seed_point), ``doors`` (centre, normal, width),
    ``num_triangles``, ``kind`` ("house" | "apartment"), ``seed``.
    """
    cfg = config if config is not None else HouseConfig()
    cfg.validate()
    rng = np.random.default_rng(seed)
    has_stairs = cfg.max_levels >= 2 and rng.random() < cfg.stairs_prob
    want_ramp = rng.random() < cfg.ramp_prob
    kind = "house" if has_stairs or rng.random() >= cfg.apartment_prob else "apartment"
    stair = None
    if kind == "house":
        dims, zc, wc, stair = _house_plan(rng, cfg, has_stairs)
    else:
        dims = _dims(rng, cfg, 7.0)
    n_levels = 2 if has_stairs else 1
    spacing = dims.height + dims.slab
    levels: list[Level] = []
    for li in range(n_levels):
        if kind == "house":
            rooms, doors = _house_level(li, dims, zc, wc, stair.hall if stair else None, n_levels, cfg, rng)
        else:
            rooms, doors = _apartment_level(dims, cfg, rng)
        for r in rooms:
            r.level = li
        levels.append(Level(li * spacing, rooms, doors))
    off = (dims.wall / 2 + 0.05, dims.wall / 2 + 0.05)

    b = MeshBuilder()
    for name in CATEGORIES:
        b.category_id(name)
    ext_rgb = jitter(EXTERIOR_WALL, rng, 0.05)
    meta_rooms: list[dict] = []
    all_states: list[list[_RoomState]] = []
    for li, lvl in enumerate(levels):
        states = []
        for r in lvl.rooms:
            xs = [q[0] for q in r.rects] + [q[2] for q in r.rects]
            zs = [q[1] for q in r.rects] + [q[3] for q in r.rects]
            info = {"type": r.type, "level": li,
                    "bounds": [[min(xs) + off[0], lvl.y, min(zs) + off[1]], [max(xs) + off[0], lvl.y + dims.height, max(zs) + off[1]]],
                    "rects": [list(_shift(q, off)) for q in r.rects]}
            r.index = b.add_room(info)
            meta_rooms.append(info)
            states.append(_RoomState(r, wall_color(r.type, rng), []))
        all_states.append(states)

    top_level = n_levels - 1
    opening = _shift(stair.opening, off) if stair else None
    for li, (lvl, states) in enumerate(zip(levels, all_states)):
        top = lvl.y + dims.height + (dims.slab if li == top_level else 0.0)
        for st in states:  # floors and ceilings
            fcol = floor_color(st.room.type, rng)
            ccol = jitter((242, 242, 238), rng, 0.02)
            for q in st.room.rects:
                q = _shift(q, off)
                floors = _subtract(q, opening) if (opening and li > 0 and st.room.type == "stairwell") else [q]
                for fr in floors:
                    y0 = lvl.y - dims.slab + (0.02 if li > 0 else 0.0)
                    b.add_box((fr[0], y0, fr[1]), (fr[2], lvl.y, fr[3]), "floor", fcol, st.room.index)
                ceils = _subtract(q, opening) if (opening and li < top_level and st.room.type == "stairwell") else [q]
                for cr in ceils:
                    y1 = lvl.y + dims.height + (dims.slab if li == top_level else 0.02)
                    b.add_box((cr[0], lvl.y + dims.height, cr[1]), (cr[2], y1, cr[3]), "ceiling", ccol, st.room.index)
        for st in states:
            st.grid = RoomGrid([_shift(q, off) for q in st.room.rects], [])
        _build_walls(b, lvl, states, dims, top, cfg, off, rng, ext_rgb)
        for st in states:
            grid = RoomGrid([_shift(q, off) for q in st.room.rects], st.walls)
            grid.tall_block = st.grid.tall_block
            st.grid = grid
        for d in lvl.doors:  # door clear zones and connectivity seeds
            for k, ri in enumerate(d.rooms):
                if ri < 0:
                    continue
                st = states[ri]
                side = _door_side(d, st.room)
                st.grid.reserved[st.grid._slice(_door_zone(d, side, dims, cfg.door_clear_depth, off))] = True
                mid = (d.lo + d.hi) / 2
                depth = d.c + side * (dims.wall / 2 + 0.45)
                x, z = (depth + off[0], mid + off[1]) if d.axis == "x" else (mid + off[0], depth + off[1])
                st.grid.seeds.append(st.grid.cell(x, z))

    stairs_meta, ramps_meta, platforms_meta = [], [], []
    if stair is not None:
        sx, sz = stair.x0 + off[0], stair.z0 + off[1]
        b.add_stairs((sx, 0.0, sz), 0, stair.width, stair.rise, stair.run, stair.steps, "stairs",
                     instance_color("stairs", rng), levels[0].rooms[-1].index)
        x1 = sx + stair.steps * stair.run
        stairs_meta.append({
            "bounds": [[sx, 0.0, sz], [x1, levels[1].y, sz + stair.width]], "rise": stair.rise, "run": stair.run,
            "steps": stair.steps, "width": stair.width, "direction": [1.0, 0.0, 0.0], "from_level": 0, "to_level": 1,
        })
        up_room = levels[1].rooms[-1].index
        rail = instance_color("railing", rng, 0.03)
        y1 = levels[1].y
        b.add_box((sx, y1, sz - 0.06), (x1 - stair.run, y1 + 1.0, sz), "railing", rail, up_room)
        b.add_box((sx - 0.06, y1, sz - 0.06), (sx, y1 + 1.0, sz + stair.width), "railing", rail, up_room)
        for li in (0, 1):
            g = all_states[li][-1].grid
            g.occupy((sx - (0.06 if li else 0.0), sz - (0.06 if li else 0.0), x1 - (stair.run if li else 0.0), sz + stair.width))
            if li == 1:
                g.occupy((sx, sz, x1, sz + stair.width))
    # furniture, raised areas
    for li, (lvl, states) in enumerate(zip(levels, all_states)):
        order = sorted(range(len(states)), key=lambda i: -sum(_area(q) for q in states[i].room.rects))
        placers = {i: _Placer(states[i], lvl, dims, cfg, off, b, rng) for i in order}
        if want_ramp and not ramps_meta:
            for i in order:
                if states[i].room.type in ("living_room", "dining_room", "office", "bedroom", "kitchen"):
                    m = _raised_area(placers[i], cfg, True)
                    if m is not None:
                        ramps_meta.append(m)
                        platforms_meta.append({"bounds": m["platform_bounds"], "rise": m["rise"], "ramp": True})
                        break
        if rng.random() < cfg.platform_prob:
            cands = [i for i in order if states[i].room.type in ("living_room", "bedroom", "office")]
            if cands:
                m = _raised_area(placers[cands[0]], cfg, False)
                if m is not None:
                    platforms_meta.append({"bounds": m["platform_bounds"], "rise": m["rise"], "ramp": False})
        for i in order:
            _furnish(placers[i], states[i].room.type, cfg.clutter_density)
        for st in states:
            pt = st.grid.seed_point(cfg.walk_clearance)
            info = meta_rooms[st.room.index]
            info["seed_point"] = [pt[0], lvl.y, pt[1]] if pt is not None else None

    doors_meta = []
    for lvl in levels:
        for d in lvl.doors:
            mid = (d.lo + d.hi) / 2
            if d.axis == "x":
                centre, normal = [d.c + off[0], lvl.y, mid + off[1]], [1.0, 0.0, 0.0]
            else:
                centre, normal = [mid + off[0], lvl.y, d.c + off[1]], [0.0, 0.0, 1.0]
            rooms_g = [lvl.rooms[r].index if r >= 0 else -1 for r in d.rooms]
            doors_meta.append({"center": centre, "normal": normal, "width": d.hi - d.lo - 2 * JAMB,
                               "height": cfg.door_height - 0.05, "rooms": rooms_g, "front": d.front,
                               "level": lvl.rooms[0].level})
    mesh = b.build()
    meta = {
        "seed": int(seed), "kind": kind, "levels": [lvl.y for lvl in levels], "has_stairs": bool(stairs_meta),
        "has_ramp": bool(ramps_meta), "stairs": stairs_meta, "ramps": ramps_meta, "platforms": platforms_meta,
        "rooms": meta_rooms, "doors": doors_meta, "num_triangles": mesh.num_faces,
        "ceiling_height": dims.height, "wall_thickness": dims.wall, "slab_thickness": dims.slab,
        "footprint": [[off[0] - dims.wall / 2, off[1] - dims.wall / 2],
                      [off[0] + dims.width + dims.wall / 2, off[1] + dims.depth + dims.wall / 2]],
    }
    mesh.rooms = meta_rooms
    return mesh, meta


def room_seed_points(meta: dict) -> np.ndarray:
    """(K, 3) world foot positions, one open floor point per room that has one (m, y up)."""
    pts = [r["seed_point"] for r in meta["rooms"] if r.get("seed_point") is not None]
    return np.asarray(pts, dtype=np.float64).reshape(-1, 3)
