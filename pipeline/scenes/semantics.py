"""Semantic categories, room types and the colour palette of procedural scenes.

Colours are 8-bit sRGB triples. Each scene instance draws a small seeded variation of the base
colour (:func:`instance_color`) so rendered images read naturally (wooden floors, painted
walls, fabric sofas) without two scenes looking identical.
"""

from __future__ import annotations

import numpy as np

Color = tuple[int, int, int]

# Fixed order: procedural scenes register all of these first, so a category's index is the
# same in every generated scene.
CATEGORIES: tuple[str, ...] = (
    "wall", "floor", "ceiling", "door_frame", "door", "window", "threshold", "stairs", "railing",
    "ramp", "platform", "rug", "table", "chair", "bed", "sofa", "armchair", "coffee_table",
    "nightstand", "wardrobe", "dresser", "desk", "bookshelf", "counter", "stove", "fridge",
    "sink", "toilet", "bathtub", "mirror", "tv_stand", "tv", "cabinet", "plant", "lamp", "box",
)

ROOM_TYPES: tuple[str, ...] = (
    "living_room", "kitchen", "dining_room", "bedroom", "bathroom", "office", "hallway", "stairwell",
)

# Base colours per category (the material a viewer would expect).
BASE_COLORS: dict[str, Color] = {
    "wall": (226, 220, 206),
    "floor": (160, 118, 78),
    "ceiling": (242, 242, 238),
    "door_frame": (236, 232, 222),
    "door": (150, 104, 64),
    "window": (168, 204, 230),
    "threshold": (120, 92, 64),
    "stairs": (138, 100, 66),
    "railing": (236, 232, 222),
    "ramp": (150, 150, 156),
    "platform": (130, 96, 66),
    "rug": (150, 48, 46),
    "table": (128, 86, 52),
    "chair": (110, 74, 44),
    "bed": (232, 230, 222),
    "sofa": (88, 104, 132),
    "armchair": (132, 84, 62),
    "coffee_table": (100, 68, 42),
    "nightstand": (150, 110, 72),
    "wardrobe": (196, 170, 132),
    "dresser": (170, 130, 90),
    "desk": (180, 150, 110),
    "bookshelf": (120, 84, 54),
    "counter": (214, 214, 208),
    "stove": (44, 44, 46),
    "fridge": (222, 224, 226),
    "sink": (236, 238, 240),
    "toilet": (246, 246, 246),
    "bathtub": (244, 244, 244),
    "mirror": (196, 214, 224),
    "tv_stand": (70, 60, 54),
    "tv": (24, 24, 26),
    "cabinet": (190, 160, 120),
    "plant": (62, 128, 58),
    "lamp": (238, 224, 180),
    "box": (184, 144, 96),
}

# Floors by room type: wood in living spaces, tiles in wet rooms.
FLOOR_COLORS: dict[str, Color] = {
    "living_room": (156, 112, 72),
    "bedroom": (170, 126, 84),
    "office": (140, 100, 64),
    "dining_room": (150, 108, 70),
    "hallway": (120, 112, 104),
    "stairwell": (128, 112, 96),
    "kitchen": (200, 196, 186),
    "bathroom": (208, 214, 218),
}

# Paint per room type (walls); bathrooms and kitchens get light tile-like tones.
WALL_COLORS: dict[str, Color] = {
    "living_room": (228, 218, 196),
    "bedroom": (206, 216, 226),
    "office": (222, 226, 210),
    "dining_room": (232, 212, 192),
    "hallway": (232, 228, 218),
    "stairwell": (232, 228, 218),
    "kitchen": (238, 236, 226),
    "bathroom": (214, 230, 234),
}

EXTERIOR_WALL: Color = (176, 168, 156)

# Accent colours for small parts (book spines, pillows, cushions, fabrics).
ACCENTS: tuple[Color, ...] = (
    (170, 40, 40), (40, 80, 150), (50, 120, 70), (200, 160, 40), (120, 60, 120), (220, 220, 210),
    (60, 60, 64), (200, 110, 50),
)


def jitter(color: Color, rng: np.random.Generator, amount: float = 0.06) -> Color:
    """``color`` scaled by a random brightness factor in [1-amount, 1+amount] plus a small
    per-channel tint; clipped to [0, 255]."""
    c = np.asarray(color, dtype=np.float64)
    c = c * (1.0 + rng.uniform(-amount, amount)) + rng.uniform(-amount, amount, 3) * 40.0
    return tuple(int(v) for v in np.clip(np.round(c), 0, 255))  # type: ignore[return-value]


def instance_color(category: str, rng: np.random.Generator, amount: float = 0.06) -> Color:
    """A seeded variation of the category's base colour (grey for unknown categories)."""
    return jitter(BASE_COLORS.get(category, (180, 180, 180)), rng, amount)


def floor_color(room_type: str, rng: np.random.Generator) -> Color:
    """Floor material colour of a room type, with per-room variation."""
    return jitter(FLOOR_COLORS.get(room_type, BASE_COLORS["floor"]), rng, 0.08)


def wall_color(room_type: str, rng: np.random.Generator) -> Color:
    """Interior paint colour of a room type, with per-room variation."""
    return jitter(WALL_COLORS.get(room_type, BASE_COLORS["wall"]), rng, 0.04)


def accent_color(rng: np.random.Generator) -> Color:
    """A random accent colour (fabrics, books, pillows)."""
    return jitter(ACCENTS[int(rng.integers(len(ACCENTS)))], rng, 0.08)


def shade(color: Color, factor: float) -> Color:
    """``color`` darkened (factor < 1) or lightened (> 1), clipped."""
    return tuple(int(v) for v in np.clip(np.round(np.asarray(color, float) * factor), 0, 255))  # type: ignore[return-value]
