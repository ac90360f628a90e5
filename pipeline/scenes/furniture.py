"""Furniture models built from labelled boxes and prisms (metres, y-up world).

Each item is modelled in a local frame: ``u`` across its width ``[0, w]``, ``v`` from its back
(``v = 0``, the side against a wall) to its front ``[0, d]``, and height above the floor. A
:class:`Frame` maps that frame onto an axis-aligned world footprint facing one of four
directions, so every part stays an axis-aligned box. Every part of an item carries the item's
category; proportions follow common furniture sizes so items read correctly when rendered.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from pipeline.scenes.builder import MeshBuilder
from pipeline.scenes.semantics import Color, accent_color, instance_color, jitter, shade

# Facing of an item's front (+v) in the world: 0 = +z, 1 = +x, 2 = -z, 3 = -x.
FACING_VECTORS: tuple[tuple[int, int], ...] = ((0, 1), (1, 0), (0, -1), (-1, 0))


@dataclasses.dataclass(frozen=True)
class Frame:
    """An item's world footprint ``[x0, x1] x [z0, z1]`` (m) on the floor at height ``y``,
    front facing ``facing`` (see :data:`FACING_VECTORS`), belonging to room ``room``."""

    x0: float
    z0: float
    x1: float
    z1: float
    facing: int
    y: float
    room: int

    @property
    def w(self) -> float:
        """Width along local u (m)."""
        return self.x1 - self.x0 if self.facing % 2 == 0 else self.z1 - self.z0

    @property
    def d(self) -> float:
        """Depth along local v, back to front (m)."""
        return self.z1 - self.z0 if self.facing % 2 == 0 else self.x1 - self.x0

    def to_world(self, u: float, v: float) -> tuple[float, float]:
        """World (x, z) of local (u, v)."""
        if self.facing == 0:
            return self.x0 + u, self.z0 + v
        if self.facing == 1:
            return self.x0 + v, self.z1 - u
        if self.facing == 2:
            return self.x1 - u, self.z1 - v
        return self.x1 - v, self.z0 + u

    def box(self, b: MeshBuilder, u0: float, u1: float, y0: float, y1: float, v0: float, v1: float,
            category: str, color: Color) -> None:
        """Box over local ``[u0,u1] x [v0,v1]`` between heights ``y0 < y1`` above the floor."""
        xa, za = self.to_world(u0, v0)
        xb, zb = self.to_world(u1, v1)
        b.add_box((min(xa, xb), self.y + y0, min(za, zb)), (max(xa, xb), self.y + y1, max(za, zb)),
                  category, color, self.room)

    def prism(self, b: MeshBuilder, u: float, v: float, radius: float, y0: float, y1: float,
              category: str, color: Color, radius_top: float | None = None, sides: int = 10) -> None:
        """Vertical prism centred at local (u, v) between heights y0 < y1 above the floor."""
        b.add_prism(self.to_world(u, v), radius, self.y + y0, self.y + y1, category, color, self.room,
                    sides=sides, radius_top=radius_top)


# Footprint ranges (width, depth) in metres, before rotation.
SIZES: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "bed": ((1.4, 1.8), (2.0, 2.15)),
    "single_bed": ((0.9, 1.0), (1.95, 2.05)),
    "nightstand": ((0.4, 0.5), (0.38, 0.45)),
    "wardrobe": ((1.0, 2.0), (0.58, 0.62)),
    "dresser": ((0.9, 1.4), (0.45, 0.52)),
    "desk": ((1.1, 1.6), (0.6, 0.75)),
    "chair": ((0.42, 0.48), (0.44, 0.5)),
    "sofa": ((1.8, 2.4), (0.85, 0.95)),
    "armchair": ((0.8, 0.95), (0.8, 0.9)),
    "coffee_table": ((0.9, 1.2), (0.5, 0.65)),
    "tv_stand": ((1.2, 1.8), (0.38, 0.45)),
    "bookshelf": ((0.8, 1.2), (0.3, 0.36)),
    "counter": ((1.8, 3.2), (0.6, 0.62)),
    "fridge": ((0.65, 0.75), (0.66, 0.72)),
    "sink": ((0.55, 0.8), (0.44, 0.5)),
    "toilet": ((0.4, 0.45), (0.66, 0.72)),
    "bathtub": ((1.6, 1.75), (0.72, 0.8)),
    "dining_table": ((1.3, 1.9), (0.8, 1.0)),
    "side_table": ((0.7, 0.9), (0.7, 0.9)),
    "cabinet": ((0.8, 1.4), (0.35, 0.45)),
    "plant": ((0.4, 0.55), (0.4, 0.55)),
    "floor_lamp": ((0.34, 0.4), (0.34, 0.4)),
    "box": ((0.35, 0.7), (0.3, 0.55)),
}


def sample_size(kind: str, rng: np.random.Generator) -> tuple[float, float]:
    """Random (width, depth) in metres of an item kind."""
    (w0, w1), (d0, d1) = SIZES[kind]
    return float(rng.uniform(w0, w1)), float(rng.uniform(d0, d1))


def _legs(f: Frame, b: MeshBuilder, u0: float, u1: float, v0: float, v1: float, h: float, s: float,
          cat: str, col: Color) -> None:
    """Four square legs of side ``s`` at the corners of ``[u0,u1] x [v0,v1]``, height ``h``."""
    for u in (u0, u1 - s):
        for v in (v0, v1 - s):
            f.box(b, u, u + s, 0.0, h, v, v + s, cat, col)


def bed(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Frame, mattress, blanket, pillows and a headboard at the back (v = 0)."""
    w, d = f.w, f.d
    wood = instance_color("nightstand", rng)
    f.box(b, 0.0, w, 0.0, 0.3, 0.05, d, "bed", wood)
    f.box(b, 0.0, w, 0.0, float(rng.uniform(0.95, 1.2)), 0.0, 0.06, "bed", shade(wood, 0.85))
    f.box(b, 0.03, w - 0.03, 0.3, 0.52, 0.08, d - 0.03, "bed", instance_color("bed", rng))
    f.box(b, 0.0, w, 0.4, 0.55, 0.65, d, "bed", accent_color(rng))
    n = 2 if w > 1.2 else 1
    pw = (w - 0.2) / n
    for i in range(n):
        f.box(b, 0.1 + i * pw + 0.03, 0.1 + (i + 1) * pw - 0.03, 0.52, 0.64, 0.12, 0.5, "bed",
              jitter((240, 240, 236), rng, 0.03))


def nightstand(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Small drawer cabinet with a table lamp on top."""
    w, d = f.w, f.d
    col = instance_color("nightstand", rng)
    f.box(b, 0.0, w, 0.0, 0.55, 0.0, d, "nightstand", col)
    f.box(b, 0.03, w - 0.03, 0.3, 0.5, d, d + 0.01, "nightstand", shade(col, 0.8))
    f.prism(b, w / 2, d / 2, 0.07, 0.55, 0.85, "lamp", (200, 196, 188), sides=8)
    f.prism(b, w / 2, d / 2, 0.14, 0.85, 1.05, "lamp", instance_color("lamp", rng), radius_top=0.09, sides=10)


def wardrobe(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Tall cabinet with door panels and handles."""
    w, d = f.w, f.d
    h = float(rng.uniform(1.95, 2.2))
    col = instance_color("wardrobe", rng)
    f.box(b, 0.0, w, 0.0, h, 0.0, d, "wardrobe", col)
    doors = max(2, int(round(w / 0.5)))
    dw = w / doors
    for i in range(doors):
        f.box(b, i * dw + 0.01, (i + 1) * dw - 0.01, 0.08, h - 0.04, d, d + 0.015, "wardrobe", shade(col, 1.06))
        hu = (i + 1) * dw - 0.06 if i % 2 == 0 else i * dw + 0.04
        f.box(b, hu, hu + 0.02, 0.95, 1.2, d + 0.015, d + 0.04, "wardrobe", (90, 90, 94))


def dresser(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Chest of drawers with a mirror on the wall above."""
    w, d = f.w, f.d
    col = instance_color("dresser", rng)
    f.box(b, 0.0, w, 0.0, 0.82, 0.0, d, "dresser", col)
    for k in range(3):
        y = 0.08 + k * 0.25
        f.box(b, 0.03, w - 0.03, y, y + 0.22, d, d + 0.012, "dresser", shade(col, 0.9))
        f.box(b, w / 2 - 0.08, w / 2 + 0.08, y + 0.1, y + 0.13, d + 0.012, d + 0.035, "dresser", (80, 80, 84))
    f.box(b, 0.15, w - 0.15, 1.05, 1.75, 0.0, 0.025, "mirror", instance_color("mirror", rng))


def table(f: Frame, b: MeshBuilder, rng: np.random.Generator, height: float = 0.75,
          category: str = "table") -> None:
    """Four legs under an overhanging top (the agent cannot stand under it)."""
    w, d = f.w, f.d
    col = instance_color(category, rng)
    ov = min(0.1, 0.12 * min(w, d))
    _legs(f, b, ov, w - ov, ov, d - ov, height - 0.04, 0.06, category, shade(col, 0.85))
    f.box(b, 0.0, w, height - 0.04, height, 0.0, d, category, col)
    f.box(b, ov, w - ov, height - 0.12, height - 0.04, ov, d - ov, category, shade(col, 0.8))


def chair(f: Frame, b: MeshBuilder, rng: np.random.Generator, color: Color | None = None) -> None:
    """Four legs, a seat and a backrest at the back (v = 0); front faces +v."""
    w, d = f.w, f.d
    col = color if color is not None else instance_color("chair", rng)
    seat = 0.45
    _legs(f, b, 0.0, w, 0.0, d, seat - 0.04, 0.04, "chair", shade(col, 0.8))
    f.box(b, 0.0, w, seat - 0.04, seat, 0.0, d, "chair", col)
    f.box(b, 0.0, w, seat, 0.9, 0.0, 0.05, "chair", col)


def desk(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Writing desk (table with a drawer block) and a monitor."""
    w, d = f.w, f.d
    col = instance_color("desk", rng)
    _legs(f, b, 0.0, w, 0.0, d, 0.72, 0.05, "desk", shade(col, 0.8))
    f.box(b, 0.0, w, 0.72, 0.75, 0.0, d, "desk", col)
    f.box(b, w - 0.42, w - 0.02, 0.1, 0.72, 0.02, d - 0.02, "desk", shade(col, 0.92))
    f.box(b, w / 2 - 0.28, w / 2 + 0.28, 0.9, 1.2, 0.12, 0.15, "tv", (30, 30, 32))
    f.box(b, w / 2 - 0.03, w / 2 + 0.03, 0.75, 0.9, 0.1, 0.16, "tv", (60, 60, 62))


def sofa(f: Frame, b: MeshBuilder, rng: np.random.Generator, category: str = "sofa") -> None:
    """Base, seat cushions, backrest at the back and two arms."""
    w, d = f.w, f.d
    col = instance_color(category, rng, 0.1)
    arm = 0.16 if category == "sofa" else 0.14
    f.box(b, 0.0, w, 0.0, 0.38, 0.0, d, category, shade(col, 0.9))
    f.box(b, 0.0, w, 0.38, 0.85, 0.0, 0.22, category, col)
    f.box(b, 0.0, arm, 0.38, 0.62, 0.0, d, category, col)
    f.box(b, w - arm, w, 0.38, 0.62, 0.0, d, category, col)
    n = max(1, int(round((w - 2 * arm) / 0.65)))
    cw = (w - 2 * arm) / n
    for i in range(n):
        f.box(b, arm + i * cw + 0.01, arm + (i + 1) * cw - 0.01, 0.38, 0.48, 0.22, d - 0.01, category,
              shade(col, 1.08))
    if category == "sofa":
        f.box(b, arm + 0.05, arm + 0.45, 0.48, 0.8, 0.22, 0.34, category, accent_color(rng))


def coffee_table(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Low table with legs."""
    table(f, b, rng, height=0.42, category="coffee_table")


def tv_stand(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Low cabinet with a flat TV (dark bezel, black screen) on a foot."""
    w, d = f.w, f.d
    f.box(b, 0.0, w, 0.0, 0.5, 0.0, d, "tv_stand", instance_color("tv_stand", rng))
    tw = min(w - 0.1, float(rng.uniform(0.95, 1.4)))
    th = tw * 0.58
    u0 = (w - tw) / 2
    f.box(b, w / 2 - 0.15, w / 2 + 0.15, 0.5, 0.52, d / 2 - 0.1, d / 2 + 0.1, "tv", (40, 40, 42))
    f.box(b, w / 2 - 0.03, w / 2 + 0.03, 0.52, 0.62, d / 2 - 0.03, d / 2 + 0.03, "tv", (40, 40, 42))
    f.box(b, u0, u0 + tw, 0.6, 0.6 + th, d / 2 - 0.03, d / 2 + 0.02, "tv", (46, 46, 50))
    f.box(b, u0 + 0.02, u0 + tw - 0.02, 0.62, 0.58 + th, d / 2 + 0.02, d / 2 + 0.03, "tv", (12, 12, 16))


def bookshelf(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Open bookcase: sides, back, shelves and rows of books."""
    w, d = f.w, f.d
    h = float(rng.uniform(1.7, 2.0))
    col = instance_color("bookshelf", rng)
    s = 0.025
    f.box(b, 0.0, s, 0.0, h, 0.0, d, "bookshelf", col)
    f.box(b, w - s, w, 0.0, h, 0.0, d, "bookshelf", col)
    f.box(b, s, w - s, 0.0, h, 0.0, 0.015, "bookshelf", shade(col, 0.85))
    shelves = max(3, int(h / 0.36))
    gap = h / shelves
    for k in range(shelves + 1):
        y = min(k * gap, h - s)
        f.box(b, s, w - s, y, y + s, 0.0, d, "bookshelf", col)
        if k == shelves:
            break
        u = s + 0.02
        while u < w - s - 0.06:
            bw = float(rng.uniform(0.025, 0.06))
            bh = float(rng.uniform(0.6, 0.9)) * (gap - s)
            if rng.random() < 0.85:
                f.box(b, u, u + bw, y + s, y + s + bh, 0.02, d - 0.03, "bookshelf", accent_color(rng))
            u += bw + 0.004
            if rng.random() < 0.08:
                u += 0.12


def counter(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Kitchen base cabinets, worktop with a sink basin and a hob, wall cabinets above."""
    w, d = f.w, f.d
    cab = instance_color("cabinet", rng)
    f.box(b, 0.0, w, 0.0, 0.1, 0.05, d - 0.05, "counter", shade(cab, 0.6))
    f.box(b, 0.0, w, 0.1, 0.86, 0.0, d - 0.03, "counter", cab)
    n = max(1, int(w / 0.6))
    for i in range(n):
        f.box(b, i * w / n + 0.01, (i + 1) * w / n - 0.01, 0.12, 0.84, d - 0.03, d - 0.015, "counter",
              shade(cab, 1.05))
    top = instance_color("counter", rng)
    f.box(b, 0.0, w, 0.86, 0.9, 0.0, d + 0.02, "counter", top)
    su = float(rng.uniform(0.2, max(0.21, w - 1.5)))
    f.box(b, su, su + 0.6, 0.9, 0.905, 0.12, d - 0.1, "sink", (150, 154, 158))
    f.prism(b, su + 0.3, 0.08, 0.015, 0.9, 1.15, "sink", (180, 184, 190), sides=6)
    hu = su + 0.75 if su + 1.4 <= w else max(0.05, su - 0.7)
    if hu + 0.6 <= w:
        f.box(b, hu, hu + 0.6, 0.9, 0.92, 0.05, d - 0.05, "stove", instance_color("stove", rng))
        for du, dv in ((0.15, 0.15), (0.45, 0.15), (0.15, 0.4), (0.45, 0.4)):
            f.prism(b, hu + du, 0.05 + dv, 0.08, 0.92, 0.925, "stove", (90, 90, 92), sides=8)
    f.box(b, 0.0, w, 1.45, 2.15, 0.0, 0.35, "cabinet", shade(cab, 1.03))


def fridge(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Tall two-door fridge with handles."""
    w, d = f.w, f.d
    h = float(rng.uniform(1.75, 1.95))
    col = instance_color("fridge", rng, 0.03)
    f.box(b, 0.0, w, 0.0, h, 0.0, d, "fridge", col)
    f.box(b, 0.02, w - 0.02, 1.1, 1.115, d, d + 0.01, "fridge", shade(col, 0.75))
    f.box(b, w - 0.08, w - 0.05, 0.75, 1.05, d, d + 0.05, "fridge", (140, 140, 144))
    f.box(b, w - 0.08, w - 0.05, 1.2, 1.45, d, d + 0.05, "fridge", (140, 140, 144))


def sink(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Vanity cabinet with a basin, a tap and a mirror above."""
    w, d = f.w, f.d
    col = instance_color("cabinet", rng)
    f.box(b, 0.0, w, 0.0, 0.8, 0.0, d, "sink", col)
    f.box(b, 0.05, w - 0.05, 0.8, 0.88, 0.05, d - 0.03, "sink", instance_color("sink", rng, 0.02))
    f.box(b, 0.12, w - 0.12, 0.88, 0.885, 0.12, d - 0.08, "sink", (200, 204, 208))
    f.prism(b, w / 2, 0.07, 0.015, 0.88, 1.05, "sink", (180, 184, 190), sides=6)
    f.box(b, 0.05, w - 0.05, 1.15, 1.85, 0.0, 0.02, "mirror", instance_color("mirror", rng))


def toilet(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Tank against the wall and a round bowl with a seat in front."""
    w, d = f.w, f.d
    col = instance_color("toilet", rng, 0.02)
    f.box(b, 0.0, w, 0.35, 0.8, 0.0, 0.18, "toilet", col)
    f.box(b, w / 2 - 0.12, w / 2 + 0.12, 0.0, 0.35, 0.1, 0.3, "toilet", col)
    r = min(w / 2, (d - 0.25) / 2)
    f.prism(b, w / 2, d - r, r * 0.75, 0.0, 0.38, "toilet", col, radius_top=r, sides=12)
    f.prism(b, w / 2, d - r, r, 0.38, 0.41, "toilet", shade(col, 0.96), sides=12)


def bathtub(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Open tub: bottom and four rims (height 0.55 m)."""
    w, d = f.w, f.d
    col = instance_color("bathtub", rng, 0.02)
    h, t = 0.56, 0.07
    f.box(b, 0.0, w, 0.0, 0.12, 0.0, d, "bathtub", col)
    f.box(b, 0.0, w, 0.12, h, 0.0, t, "bathtub", col)
    f.box(b, 0.0, w, 0.12, h, d - t, d, "bathtub", col)
    f.box(b, 0.0, t, 0.12, h, t, d - t, "bathtub", col)
    f.box(b, w - t, w, 0.12, h, t, d - t, "bathtub", col)
    f.prism(b, 0.15, 0.04, 0.02, h, h + 0.2, "bathtub", (180, 184, 190), sides=6)


def cabinet(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Low sideboard / shoe cabinet with doors."""
    w, d = f.w, f.d
    col = instance_color("cabinet", rng)
    h = float(rng.uniform(0.75, 0.95))
    f.box(b, 0.0, w, 0.06, h, 0.0, d, "cabinet", col)
    f.box(b, 0.03, w - 0.03, 0.0, 0.06, 0.03, d - 0.03, "cabinet", shade(col, 0.6))
    f.box(b, 0.02, w / 2 - 0.01, 0.09, h - 0.03, d, d + 0.012, "cabinet", shade(col, 1.05))
    f.box(b, w / 2 + 0.01, w - 0.02, 0.09, h - 0.03, d, d + 0.012, "cabinet", shade(col, 1.05))


def plant(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Terracotta pot with stacked foliage frusta."""
    w, d = f.w, f.d
    r = min(w, d) / 2
    pot_h = float(rng.uniform(0.28, 0.42))
    f.prism(b, w / 2, d / 2, r * 0.55, 0.0, pot_h, "plant", jitter((176, 96, 60), rng), radius_top=r * 0.75)
    green = instance_color("plant", rng, 0.12)
    y = pot_h
    for k in range(int(rng.integers(2, 4))):
        hh = float(rng.uniform(0.25, 0.45))
        f.prism(b, w / 2, d / 2, r * (1.0 - 0.2 * k), y, y + hh, "plant", shade(green, 1.0 + 0.08 * k),
                radius_top=r * (0.5 - 0.1 * k), sides=8)
        y += hh * 0.7


def floor_lamp(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Round base, thin pole and a conical shade."""
    w, d = f.w, f.d
    metal = jitter((70, 70, 74), rng)
    f.prism(b, w / 2, d / 2, min(w, d) * 0.45, 0.0, 0.03, "lamp", metal)
    f.prism(b, w / 2, d / 2, 0.015, 0.03, 1.45, "lamp", metal, sides=6)
    f.prism(b, w / 2, d / 2, 0.2, 1.4, 1.7, "lamp", instance_color("lamp", rng), radius_top=0.12)


def box(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """A stack of one or two cardboard boxes (an obstacle too high to step over)."""
    w, d = f.w, f.d
    h = float(rng.uniform(0.3, 0.55))
    f.box(b, 0.0, w, 0.0, h, 0.0, d, "box", instance_color("box", rng, 0.08))
    if rng.random() < 0.4:
        f.box(b, 0.05, w * 0.8, h, h + float(rng.uniform(0.2, 0.35)), 0.05, d * 0.85, "box",
              instance_color("box", rng, 0.1))


def rug(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Flat rug 1 cm thick with a border (crossable)."""
    w, d = f.w, f.d
    col = accent_color(rng)
    f.box(b, 0.0, w, 0.0, 0.008, 0.0, d, "rug", shade(col, 0.7))
    f.box(b, 0.08, w - 0.08, 0.008, 0.01, 0.08, d - 0.08, "rug", col)


def armchair(f: Frame, b: MeshBuilder, rng: np.random.Generator) -> None:
    """Single-seat upholstered chair."""
    sofa(f, b, rng, category="armchair")


BUILDERS: dict[str, Callable[[Frame, MeshBuilder, np.random.Generator], None]] = {
    "bed": bed, "single_bed": bed, "nightstand": nightstand, "wardrobe": wardrobe, "dresser": dresser,
    "desk": desk, "chair": chair, "sofa": sofa, "armchair": armchair, "coffee_table": coffee_table,
    "tv_stand": tv_stand, "bookshelf": bookshelf, "counter": counter, "fridge": fridge, "sink": sink,
    "toilet": toilet, "bathtub": bathtub, "dining_table": table, "side_table": table, "cabinet": cabinet,
    "plant": plant, "floor_lamp": floor_lamp, "box": box, "rug": rug,
}


def build_item(kind: str, frame: Frame, builder: MeshBuilder, rng: np.random.Generator) -> None:
    """Add item ``kind`` (a key of :data:`BUILDERS`) in ``frame``."""
    BUILDERS[kind](frame, builder, rng)
