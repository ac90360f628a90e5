"""R2R-style instructions from a reference path and the scene's semantics.

Two steps, both deterministic:

* :func:`describe_path` turns a path (graph nodes and the walkable polyline between consecutive
  nodes) into a structured :class:`PathDescription`: the initial turn from the start heading,
  *legs* (runs of the path between two turns larger than ``turn_threshold``) with the rooms left
  and entered, stairs/ramps climbed or descended, the landmark passed, the turn at the end of
  the leg, and the stop target (the landmark and room at the goal, or the top/bottom of the
  stairs).
* :func:`generate_instruction` writes English text from it with seeded choices among several
  templates and synonyms (verbs, connectors, landmark and room names), so a reader has to
  understand the words, not match one fixed template.

Only landmarks that are **visible** from the path are ever named: visibility, instances and the
rooms under the path come from :class:`pipeline.nav.landmarks.SceneSemantics` (ray casting from
the embodiment's camera height at points every ``sample_spacing`` m along the path, within
``visibility_range`` and ``visibility_fov`` around the walking direction; the stop landmark
is looked for all around the goal).

Scenes without object labels (real meshes with no annotations) get instructions of turns,
distances, stairs (from the height change) and stops only.

Frames: world y-up metres; headings radians clockwise from +z (``pipeline.conventions``);
a turn angle is ``new heading - old heading`` wrapped to (-pi, pi]: positive = right.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any, Sequence

import numpy as np

from pipeline.conventions import direction_to_heading
from pipeline.nav.landmarks import SceneSemantics

# Names a reader may meet for each landmark category (first = canonical).
LANDMARK_NAMES: dict[str, tuple[str, ...]] = {
    "table": ("table",), "chair": ("chair",), "bed": ("bed",), "sofa": ("sofa", "couch"),
    "armchair": ("armchair", "easy chair"), "coffee_table": ("coffee table", "low table"),
    "nightstand": ("nightstand", "bedside table"), "wardrobe": ("wardrobe", "closet"),
    "dresser": ("dresser", "chest of drawers"), "desk": ("desk",),
    "bookshelf": ("bookshelf", "bookcase", "shelves"), "counter": ("counter", "kitchen counter"),
    "stove": ("stove", "cooker"), "fridge": ("fridge", "refrigerator"), "sink": ("sink",),
    "toilet": ("toilet",), "bathtub": ("bathtub", "tub"), "mirror": ("mirror",),
    "tv_stand": ("TV stand", "TV cabinet"), "tv": ("TV", "television"), "cabinet": ("cabinet", "cupboard"),
    "plant": ("plant", "potted plant"), "lamp": ("lamp", "floor lamp"),
}
ROOM_NAMES: dict[str, tuple[str, ...]] = {
    "living_room": ("living room", "lounge"), "kitchen": ("kitchen",), "dining_room": ("dining room",),
    "bedroom": ("bedroom",), "bathroom": ("bathroom", "restroom"), "office": ("office", "study"),
    "hallway": ("hallway", "hall", "corridor"), "stairwell": ("stairwell", "stair hall"),
}


@dataclasses.dataclass(frozen=True)
class InstructionConfig:
    """Instruction settings (metres, degrees); params.yaml ``episodes.instructions``.

    camera_height: eye height above the foot for visibility rays (the embodiment's camera).
    visibility_range: farthest horizontal distance at which a landmark counts as seen.
    visibility_fov: full horizontal angle around the walking direction that is looked at.
    pass_distance: a landmark is "passed" on a leg when the leg comes this close (horizontal).
    stop_distance: a landmark names the stop when the goal is this close to it.
    sample_spacing: spacing of the path points used for visibility and rooms.
    turn_threshold: heading changes above this are turns (R2R: clear turns only).
    slight_turn: turns up to this are "slight"; above ``around_turn`` "turn around".
    stairs_rise: a leg whose height changes by this much goes up/down the stairs or ramp.
    object_samples: sample points (face centroids) per object instance for the rays.
    landmark_prob: chance that a leg's passed landmark is named (R2R annotators name some);
        a leg with nothing else to say names it whenever it is at least ``quiet_leg`` long.
    color_prob: chance that a named landmark gets its colour ("the grey sofa"), from the
        median colour of its faces.
    quiet_leg: a leg without room change, stairs or named landmark is left unsaid when
        shorter than this (the turns around it carry the route), else "walk about N metres".
    min_leg: plain legs shorter than this between two turns are dropped and the two turns
        added up.
    """

    camera_height: float = 1.25
    visibility_range: float = 5.0
    visibility_fov: float = 200.0
    pass_distance: float = 2.0
    stop_distance: float = 2.0
    sample_spacing: float = 0.5
    turn_threshold: float = 30.0
    slight_turn: float = 55.0
    around_turn: float = 150.0
    stairs_rise: float = 0.3
    object_samples: int = 12
    landmark_prob: float = 0.75
    color_prob: float = 0.4
    quiet_leg: float = 1.5
    min_leg: float = 1.5

    def validate(self) -> None:
        for k in ("camera_height", "visibility_range", "pass_distance", "stop_distance", "sample_spacing"):
            if not getattr(self, k) > 0:
                raise ValueError(f"{k} must be > 0, got {getattr(self, k)}")
        if not 0 < self.visibility_fov <= 360:
            raise ValueError(f"visibility_fov must be in (0, 360] degrees, got {self.visibility_fov}")
        if not 0 <= self.turn_threshold <= self.slight_turn <= self.around_turn <= 180:
            raise ValueError("need 0 <= turn_threshold <= slight_turn <= around_turn <= 180 degrees")
        if self.object_samples < 1:
            raise ValueError(f"object_samples must be >= 1, got {self.object_samples}")
        if not 0 <= self.landmark_prob <= 1 or not 0 <= self.color_prob <= 1 or self.quiet_leg < 0:
            raise ValueError(f"need landmark_prob in [0, 1] and quiet_leg >= 0, got {self.landmark_prob}, {self.quiet_leg}")


# ----------------------------------------------------------------------------- description


@dataclasses.dataclass
class Leg:
    """A run of the path between two turns (path node indices ``start``..``end``)."""

    start: int
    end: int
    length: float  # walked metres
    rooms: list[str]  # room types entered in order, the first = where the leg starts ([] unknown)
    room_ids: list[int]
    climb: float  # net height change, m
    connector: str | None  # "stairs" | "ramp" | None
    landmark: str | None  # category of the landmark passed
    landmark_room: str | None
    turn: str | None  # turn at the end node: left/right/slight_left/slight_right/around; None at the goal
    turn_deg: float = 0.0
    landmark_color: str | None = None


@dataclasses.dataclass
class PathDescription:
    """Structured description of a path (what the instruction says, before wording)."""

    initial_turn: str | None  # turn from the start heading to the first leg's direction
    legs: list[Leg]
    stop_landmark: str | None
    stop_room: str | None
    stop_stairs: str | None  # "top" | "bottom" | None
    label_free: bool
    visible: list[str]  # categories of every landmark instance visible from the path (by instance order)
    room_sequence: list[str]
    stop_color: str | None = None

    def landmarks(self) -> list[str]:
        """Landmark categories named along the path in order (stop landmark last)."""
        out = [leg.landmark for leg in self.legs if leg.landmark]
        return out + ([self.stop_landmark] if self.stop_landmark else [])


def _turn_name(delta: float, cfg: InstructionConfig) -> str | None:
    """Turn word for a heading change (radians, positive = right)."""
    a = abs(math.degrees(delta))
    if a <= cfg.turn_threshold:
        return None
    if a > cfg.around_turn:
        return "around"
    side = "right" if delta > 0 else "left"
    return f"slight_{side}" if a <= cfg.slight_turn else side


def _wrap_pi(a: float) -> float:
    return math.remainder(a, 2.0 * math.pi)


def _heading(a: np.ndarray, b: np.ndarray) -> float:
    return float(direction_to_heading(b[0] - a[0], b[2] - a[2]))


def _resample(poly: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``spacing`` m along a polyline (both ends included) and the heading of travel."""
    poly = np.asarray(poly, np.float64)
    seg = np.diff(poly, axis=0)
    seg_len = np.linalg.norm(seg[:, [0, 2]], axis=1)
    keep = seg_len > 1e-6
    if not keep.any():
        return poly[:1], np.zeros(1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    total = cum[-1]
    s = np.linspace(0.0, total, max(2, int(math.ceil(total / spacing)) + 1))
    idx = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    # skip zero-length segments for the heading
    frac = np.where(seg_len[idx] > 0, (s - cum[idx]) / np.where(seg_len[idx] > 0, seg_len[idx], 1), 0.0)
    pts = poly[idx] + seg[idx] * frac[:, None]
    valid = np.flatnonzero(keep)
    hidx = valid[np.clip(np.searchsorted(valid, idx), 0, len(valid) - 1)]
    heads = np.asarray(direction_to_heading(seg[hidx, 0], seg[hidx, 2]), np.float64)
    return pts, heads


def _merge_connector_legs(legs: list[Leg]) -> list[Leg]:
    """Join consecutive legs on the same flight of stairs/ramp in the same direction (a
    landing turn is part of "go up the stairs")."""
    out: list[Leg] = []
    for leg in legs:
        prev = out[-1] if out else None
        if prev is not None and prev.connector and prev.connector == leg.connector and prev.climb * leg.climb > 0:
            rooms = prev.rooms + [r for r in leg.rooms if not prev.rooms or r != prev.rooms[-1]]
            ids = prev.room_ids + [r for r in leg.room_ids if not prev.room_ids or r != prev.room_ids[-1]]
            out[-1] = Leg(prev.start, leg.end, prev.length + leg.length, rooms, ids, prev.climb + leg.climb,
                          prev.connector, prev.landmark or leg.landmark, prev.landmark_room if prev.landmark else leg.landmark_room,
                          leg.turn, leg.turn_deg, prev.landmark_color if prev.landmark else leg.landmark_color)
        else:
            out.append(leg)
    return out


def _absorb_short_legs(initial_deg: float, legs: list[Leg], cfg: InstructionConfig) -> tuple[float, list[Leg]]:
    """Drop plain legs (no room change, stairs or landmark) shorter than ``cfg.min_leg`` that
    lie between two turns: the turns before and after add up to one (``turn right, walk one
    metre, turn right`` reads ``turn around``)."""
    out: list[Leg] = []
    for i, leg in enumerate(legs):
        plain = len(leg.room_ids) <= 1 and not leg.connector and not leg.landmark
        if plain and leg.turn is not None and leg.length < cfg.min_leg:
            before = out[-1].turn_deg if out else initial_deg
            net = math.degrees(_wrap_pi(math.radians(before + leg.turn_deg)))
            if out:
                prev = out[-1]
                rooms = prev.rooms + [r for r in leg.rooms if not prev.rooms or r != prev.rooms[-1]]
                ids = prev.room_ids + [r for r in leg.room_ids if not prev.room_ids or r != prev.room_ids[-1]]
                out[-1] = dataclasses.replace(prev, end=leg.end, length=prev.length + leg.length, rooms=rooms,
                                              room_ids=ids, climb=prev.climb + leg.climb,
                                              turn=_turn_name(math.radians(net), cfg), turn_deg=net)
            else:
                initial_deg = net
            continue
        out.append(leg)
    # a dropped leg may leave a turn below the threshold: its leg then runs on into the next
    merged: list[Leg] = []
    for leg in out:
        if merged and merged[-1].turn is None and merged[-1] is not out[-1]:
            prev = merged[-1]
            rooms = prev.rooms + [r for r in leg.rooms if not prev.rooms or r != prev.rooms[-1]]
            ids = prev.room_ids + [r for r in leg.room_ids if not prev.room_ids or r != prev.room_ids[-1]]
            merged[-1] = dataclasses.replace(leg, start=prev.start, length=prev.length + leg.length, rooms=rooms,
                                             room_ids=ids, climb=prev.climb + leg.climb,
                                             connector=prev.connector or leg.connector,
                                             landmark=prev.landmark or leg.landmark,
                                             landmark_room=prev.landmark_room if prev.landmark else leg.landmark_room,
                                             landmark_color=prev.landmark_color if prev.landmark else leg.landmark_color)
        else:
            merged.append(leg)
    return initial_deg, merged


def describe_path(
    sem: SceneSemantics,
    nodes: np.ndarray,
    segments: Sequence[np.ndarray],
    start_heading: float,
    config: InstructionConfig,
) -> PathDescription:
    """Structured description of a path: ``nodes`` (K, 3) graph nodes (last = goal),
    ``segments`` K-1 walkable polylines (each (P, 3), node i to node i+1), the start heading
    (radians). See the module docstring for what is described and how."""
    nodes = np.asarray(nodes, np.float64)
    k = len(nodes)
    if k < 2 or len(segments) != k - 1:
        raise ValueError(f"describe_path: need K >= 2 nodes and K-1 segments, got {k} nodes, {len(segments)} segments")
    # per-node headings in and out (first and last direction of each segment polyline)
    seg_in = [_heading(s[-2], s[-1]) if len(s) >= 2 else _heading(nodes[i], nodes[i + 1]) for i, s in enumerate(segments)]
    seg_out = [_heading(s[0], s[1]) if len(s) >= 2 else _heading(nodes[i], nodes[i + 1]) for i, s in enumerate(segments)]
    turns = [_turn_name(_wrap_pi(seg_out[i] - seg_in[i - 1]), config) for i in range(1, k - 1)]
    deltas = [math.degrees(_wrap_pi(seg_out[i] - seg_in[i - 1])) for i in range(1, k - 1)]
    initial_deg = math.degrees(_wrap_pi(seg_out[0] - start_heading))
    # sample points, per segment
    samples = [_resample(s, config.sample_spacing) for s in segments]
    pts = np.concatenate([p for p, _ in samples])
    heads = np.concatenate([h for _, h in samples])
    seg_of = np.concatenate([np.full(len(p), i) for i, (p, _) in enumerate(samples)])
    floor_cat, floor_room = sem.floor_under(pts)
    lm = sem.landmarks
    view = dict(camera_height=config.camera_height, max_range=config.visibility_range)
    vis = sem.visibility(pts, heads, lm, fov_deg=config.visibility_fov, **view)  # (N, I)
    horiz = np.full((len(pts), len(lm)), np.inf)
    for j, inst in enumerate(lm):
        d = inst.samples[None, :, :] - pts[:, None, :]
        horiz[:, j] = np.hypot(d[..., 0], d[..., 2]).min(axis=1)
    # stop: landmark instance nearest to the goal and visible from it (looking around)
    goal = nodes[-1]
    stop_vis = sem.visibility(goal[None], None, lm, fov_deg=360.0, **view)[0] if lm else np.zeros(0, bool)
    stop_idx = None
    if lm:
        gd = np.array([np.hypot(*(inst.samples[:, [0, 2]] - goal[[0, 2]]).T).min() for inst in lm])
        cand = np.flatnonzero(stop_vis & (gd <= config.stop_distance))
        if len(cand):
            stop_idx = int(cand[np.argmin(gd[cand])])
    # legs: split at turns
    cut = [0] + [i + 1 for i, t in enumerate(turns) if t is not None] + [k - 1]
    legs: list[Leg] = []
    used: set[int] = set() if stop_idx is None else {stop_idx}
    used_cats: set[str] = set() if stop_idx is None else {lm[stop_idx].category}
    for a, b in zip(cut[:-1], cut[1:]):
        m = (seg_of >= a) & (seg_of < b)
        room_ids = [r for r in np.asarray(floor_room)[m].tolist() if r >= 0]
        seq: list[int] = []
        for r in room_ids:
            if not seq or seq[-1] != r:
                seq.append(r)
        cats = [c for c, mm in zip(floor_cat, m) if mm]
        climb = float(nodes[b, 1] - nodes[a, 1])
        connector = None
        if abs(climb) >= config.stairs_rise:
            n_stairs = sum(c == "stairs" for c in cats)
            n_ramp = sum(c == "ramp" for c in cats)
            if n_stairs or n_ramp:
                connector = "stairs" if n_stairs >= n_ramp else "ramp"
            else:  # unlabelled: steep and high means stairs
                connector = "stairs" if abs(climb) >= 1.0 else "ramp"
        landmark, lroom, lcolor = None, None, None
        if lm:
            seen = vis[m].any(axis=0)
            close = horiz[m].min(axis=0)
            cand = [j for j in np.argsort(close, kind="stable") if seen[j] and close[j] <= config.pass_distance and j not in used]
            stop_cat = lm[stop_idx].category if stop_idx is not None else None
            fresh = [j for j in cand if lm[j].category not in used_cats]
            pick = (fresh or [j for j in cand if lm[j].category != stop_cat] or [None])[0]
            if pick is not None:
                used.add(int(pick))
                used_cats.add(lm[pick].category)
                landmark, lroom, lcolor = lm[pick].category, lm[pick].room, lm[pick].color
        length = float(sum(np.linalg.norm(np.diff(segments[i][:, [0, 2]], axis=0), axis=1).sum() for i in range(a, b)))
        turn = turns[b - 1] if b < k - 1 else None
        legs.append(Leg(a, b, length, [t for t in (sem.room_type(r) for r in seq) if t], seq, climb, connector,
                        landmark, lroom, turn, deltas[b - 1] if b < k - 1 else 0.0, lcolor))
    legs = _merge_connector_legs(legs)
    initial_deg, legs = _absorb_short_legs(initial_deg, legs, config)
    initial = _turn_name(math.radians(initial_deg), config)
    goal_rooms = [r for r in floor_room[-3:] if r >= 0]
    stop_room = sem.room_type(goal_rooms[-1]) if goal_rooms else None
    stop_stairs = None
    last = legs[-1]
    if stop_idx is None and last.connector == "stairs":
        stop_stairs = "top" if last.climb > 0 else "bottom"
    all_rooms: list[str] = []
    for r in floor_room:
        t = sem.room_type(r)
        if t and (not all_rooms or all_rooms[-1] != t):
            all_rooms.append(t)
    visible = [lm[j].category for j in np.flatnonzero(vis.any(axis=0) | (stop_vis if lm else False))]
    return PathDescription(initial, legs, lm[stop_idx].category if stop_idx is not None else None,
                           stop_room, stop_stairs, sem.label_free, visible, all_rooms,
                           lm[stop_idx].color if stop_idx is not None else None)


# ----------------------------------------------------------------------------- wording


def _pick(rng: np.random.Generator, options: Sequence[str]) -> str:
    return options[int(rng.integers(len(options)))]


def _lm(rng: np.random.Generator, category: str, color: str | None = None, color_prob: float = 0.0,
        tokens: dict | None = None) -> str:
    """ "the [colour] <name>": the colour word with probability ``color_prob`` (recorded in
    ``tokens["landmark_color"]``)."""
    name = _pick(rng, LANDMARK_NAMES.get(category, (category.replace("_", " "),)))
    if color and rng.random() < color_prob:
        if tokens is not None:
            tokens["landmark_color"] = color
        return f"the {color} {name}"
    return "the " + name


def _room(rng: np.random.Generator, room: str) -> str:
    return "the " + _pick(rng, ROOM_NAMES.get(room, (room.replace("_", " "),)))


def _metres(rng: np.random.Generator, length: float) -> str:
    n = max(1, int(round(length)))
    unit = _pick(rng, ("metres", "meters")) if n != 1 else _pick(rng, ("metre", "meter"))
    return f"{_pick(rng, ('about', 'around', 'roughly'))} {n} {unit}"


def _turn_phrase(rng: np.random.Generator, turn: str) -> str:
    if turn == "around":
        return _pick(rng, ("turn around", "turn back", "turn all the way around"))
    if turn.startswith("slight_"):
        side = turn[len("slight_"):]
        return _pick(rng, (f"bear {side}", f"veer {side}", f"turn slightly {side}", f"go slightly {side}"))
    return _pick(rng, (f"turn {turn}", f"take a {turn}", f"make a {turn}", f"turn to your {turn}", f"go {turn}"))


def _leg_phrase(
    rng: np.random.Generator, leg: Leg, prev_room: str | None, label_free: bool, cfg: InstructionConfig
) -> tuple[str, dict]:
    """The movement clause of one leg and its tokens ("" when the leg has nothing worth saying:
    no room change, landmark or stairs, and shorter than ``cfg.quiet_leg``)."""
    tokens: dict[str, Any] = {"type": "move", "length": round(leg.length, 2)}
    rooms = list(leg.rooms)
    if leg.connector:
        up = leg.climb > 0
        tokens["stairs"] = ("up" if up else "down") + "_" + leg.connector
        if leg.connector == "stairs":
            verbs = (("go up the stairs", "climb the stairs", "walk up the stairs", "head upstairs") if up else
                     ("go down the stairs", "walk down the stairs", "descend the stairs", "head downstairs"))
        else:
            verbs = (("go up the ramp", "walk up the ramp", "take the ramp up") if up else
                     ("go down the ramp", "walk down the ramp", "take the ramp down"))
        text = _pick(rng, verbs)
    elif len(rooms) >= 2:
        tokens["room_from"], tokens["room_to"] = rooms[0], rooms[-1]
        exit_ = _pick(rng, ("leave {a}", "exit {a}", "walk out of {a}", "go out of {a}", "step out of {a}",
                            "head out of {a}")).format(a=_room(rng, rooms[0]))
        if rooms[-1] == rooms[0]:
            target = "the other " + ROOM_NAMES.get(rooms[-1], (rooms[-1],))[0]
        else:
            target = _room(rng, rooms[-1])
        text = _pick(rng, ("{x} and enter {b}", "{x}, then go into {b}", "{x} into {b}", "{x} and walk into {b}",
                           "{x} and step into {b}", "{x} and head into {b}")).format(
            x=exit_, b=target)
    elif rooms and prev_room and rooms[0] != prev_room:
        tokens["room_to"] = rooms[0]
        text = _pick(rng, ("enter {b}", "go into {b}", "walk into {b}")).format(b=_room(rng, rooms[0]))
    else:
        text = _pick(rng, ("walk forward", "go straight", "continue straight", "head forward", "walk ahead",
                           "keep going straight", "move forward", "go forward", "walk straight ahead", "proceed forward"))
        if rooms and rng.random() < 0.5 and rooms[0] == "hallway":
            text = _pick(rng, ("walk down {r}", "go along {r}", "follow {r}")).format(r=_room(rng, rooms[0]))
            tokens["room_to"] = rooms[0]
    plain = "room_to" not in tokens and not leg.connector
    # one detail per leg is what annotators give: a room change usually stands alone
    chance = cfg.landmark_prob if plain else cfg.landmark_prob * 0.4
    named = bool(leg.landmark) and (rng.random() < chance or (plain and leg.length >= cfg.quiet_leg))
    if named:
        tokens["landmark"] = leg.landmark
        text += _pick(rng, (" past {l}", ", passing {l}", " by {l}", " and go past {l}", ", going past {l}",
                            " and walk past {l}")).format(l=_lm(rng, leg.landmark, leg.landmark_color, cfg.color_prob, tokens))
    elif plain and not label_free and leg.length < cfg.quiet_leg:
        return "", tokens
    if (label_free and not leg.connector) or (plain and not named):
        text += " " + _metres(rng, leg.length)
    return text, tokens


def _stop_phrase(
    rng: np.random.Generator, d: PathDescription, entered: str | None = None, color_prob: float = 0.0
) -> tuple[str, dict]:
    """The stop clause; ``entered`` is the room the last leg walked into (not repeated)."""
    tokens: dict[str, Any] = {"type": "stop"}
    if d.stop_landmark:
        tokens["landmark"] = d.stop_landmark
        text = _pick(rng, ("stop next to {l}", "wait by {l}", "stop in front of {l}", "stop beside {l}",
                           "stop near {l}", "stop when you reach {l}", "wait next to {l}")).format(
            l=_lm(rng, d.stop_landmark, d.stop_color, color_prob, tokens))
        if d.stop_room and d.stop_room != entered and rng.random() < 0.6:
            tokens["room"] = d.stop_room
            text += " in " + _room(rng, d.stop_room)
        return text, tokens
    if d.stop_stairs:
        tokens["stairs"] = d.stop_stairs
        return _pick(rng, ("wait at the {p} of the stairs", "stop at the {p} of the stairs")).format(p=d.stop_stairs), tokens
    if d.stop_room:
        tokens["room"] = d.stop_room
        return _pick(rng, ("stop in {r}", "wait in {r}", "stop once you are in {r}")).format(r=_room(rng, d.stop_room)), tokens
    return _pick(rng, ("stop", "stop there", "wait there", "stop and wait")), tokens


def _sentence(parts: list[str]) -> str:
    s = " ".join(parts).strip()
    return s[0].upper() + s[1:] + "." if s else ""


def generate_instruction(
    desc: PathDescription, rng: np.random.Generator, config: InstructionConfig | None = None
) -> tuple[str, list[dict]]:
    """Instruction text and the sub-instruction tokens (one dict per clause, in order; a
    ``landmark`` token only where the text names it)."""
    cfg = config or InstructionConfig()
    clauses: list[tuple[str, dict]] = []
    if desc.initial_turn:
        clauses.append((_turn_phrase(rng, desc.initial_turn), {"type": "turn", "turn": desc.initial_turn}))
    prev_room: str | None = None
    for leg in desc.legs:
        text, tokens = _leg_phrase(rng, leg, prev_room, desc.label_free, cfg)
        if text:
            clauses.append((text, tokens))
        if leg.rooms:
            prev_room = leg.rooms[-1]
        if leg.turn:
            clauses.append((_turn_phrase(rng, leg.turn), {"type": "turn", "turn": leg.turn}))
    moves = [tok for _, tok in clauses if tok.get("type") == "move"]
    entered = moves[-1].get("room_to") if moves else None
    clauses.append(_stop_phrase(rng, desc, entered, cfg.color_prob))
    # join clauses into sentences of one to three clauses with varied connectors
    sentences: list[str] = []
    current: list[str] = []
    for i, (text, _) in enumerate(clauses):
        if not current:
            current.append(text)
        else:
            if len(current) >= 2 or rng.random() < 0.35:
                sentences.append(_sentence(current))
                lead = _pick(rng, ("", "", "", "then ", "next, ", "after that, ", "now ", "from there, "))
                current = [lead + text]
            else:
                current.append(_pick(rng, ("and", "then", "and then", ",")) + " " + text)
    if current:
        sentences.append(_sentence(current))
    text = " ".join(s.replace(" , ", ", ") for s in sentences)
    text = re.sub(r"\s+", " ", text).strip()
    subs = [dict(tok, text=t) for t, tok in clauses]
    return text, subs
