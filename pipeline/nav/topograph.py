"""The paper's topological graph: GraphUpdate (Algorithm 1), the merging module, its text.

Nodes are places the agent has visited or only observed (a predicted waypoint). Node 0 is the
start; later ids are given in first-seen order, as MapGPT's place index. An edge joins two nodes
that are directly (straight-line) reachable: the current node and each waypoint predicted there.

GraphUpdate at the current node ``n``:

* ``n`` already visited: nothing is generated, the stored neighbours are reused (the same action
  options come back, the graph stays consistent).
* otherwise the waypoints predicted at ``n`` (world positions, best score first) go through the
  merging module: a waypoint within ``merge_node`` m (3-D Euclidean) of a node that existed
  before this update takes that node's id and position; among the remaining waypoints one within
  ``merge_waypoints`` m of a higher-scored one is dropped; the rest become new unvisited nodes. A
  waypoint within ``merge_node`` of ``n`` itself is dropped (no self loops). ``n`` gets an edge to
  each resulting node and is marked visited.

Any node may be the next target: :meth:`TopoGraph.path` plans over the edges (shortest by
straight edge length), so the agent can backtrack one or several steps.

Text (MapGPT's formats, paper Fig. "prompting system"): TopoGraph "Place 3 is connected with
Places 1, 4, 7" (one line per visited node, in first-visit order), VisitInfo "Place 4
(unvisited), Place 1 (visited)", Trajectory "Place 0 2 3", Supplementary Info "Place 5, which is
corresponding to Image 5" or "Nothing yet.".
"""

from __future__ import annotations

import dataclasses
from typing import Iterable, Mapping, Sequence

import networkx as nx
import numpy as np


@dataclasses.dataclass(frozen=True)
class MergeConfig:
    """Merging thresholds in metres (3-D Euclidean distance)."""

    merge_node: float = 0.5
    merge_waypoints: float = 0.5

    def validate(self) -> None:
        if self.merge_node < 0 or self.merge_waypoints < 0:
            raise ValueError(f"merge thresholds must be >= 0, got {self.merge_node}, {self.merge_waypoints}")


@dataclasses.dataclass
class WorldWaypoint:
    """A predicted waypoint: ``position`` (3,) foot on the floor, world y-up metres; ``score``."""

    position: np.ndarray
    score: float


@dataclasses.dataclass
class TopoNode:
    """One place of the graph (see docs/navigation.md)."""

    node_id: int
    position: np.ndarray
    visited: bool
    neighbours: set[int]
    image: np.ndarray | None = None


def _places(ids: Sequence[int]) -> str:
    """"Place 4" or "Places 1, 4, 7"."""
    return ("Place " if len(ids) == 1 else "Places ") + ", ".join(str(i) for i in ids)


class TopoGraph:
    """The dynamically updated topological graph with visited/unvisited nodes."""

    def __init__(self, start_position: np.ndarray, config: MergeConfig = MergeConfig()) -> None:
        config.validate()
        self.config = config
        self.nodes: dict[int, TopoNode] = {}
        self.visit_order: list[int] = []  # distinct visited ids in first-visit order
        self.add_node(start_position)

    # ------------------------------------------------------------------ structure

    def add_node(self, position: np.ndarray) -> int:
        """A new unvisited node at ``position`` (3,); returns its id (first-seen order)."""
        nid = len(self.nodes)
        self.nodes[nid] = TopoNode(nid, np.asarray(position, np.float64).reshape(3).copy(), False, set())
        return nid

    def add_edge(self, a: int, b: int) -> None:
        """Undirected edge between two distinct nodes."""
        if a == b:
            return
        self.nodes[a].neighbours.add(b)
        self.nodes[b].neighbours.add(a)

    def mark_visited(self, nid: int) -> None:
        """Mark a node visited (records the first-visit order)."""
        if not self.nodes[nid].visited:
            self.nodes[nid].visited = True
            self.visit_order.append(nid)

    def neighbours(self, nid: int) -> list[int]:
        """Sorted neighbour ids of a node."""
        return sorted(self.nodes[nid].neighbours)

    def position(self, nid: int) -> np.ndarray:
        """World position (3,) of a node."""
        return self.nodes[nid].position

    @property
    def visited_ids(self) -> list[int]:
        return [i for i, n in self.nodes.items() if n.visited]

    @property
    def unvisited_ids(self) -> list[int]:
        return [i for i, n in self.nodes.items() if not n.visited]

    def nearest(self, point: np.ndarray, candidates: Iterable[int]) -> tuple[int | None, float]:
        """Nearest candidate node to ``point`` and its 3-D distance (``(None, inf)`` if none)."""
        ids = list(candidates)
        if not ids:
            return None, float("inf")
        pos = np.stack([self.nodes[i].position for i in ids])
        d = np.linalg.norm(pos - np.asarray(point, np.float64).reshape(1, 3), axis=1)
        k = int(np.argmin(d))
        return ids[k], float(d[k])

    # ------------------------------------------------------------------ Algorithm 1

    def merge(self, current: int, waypoints: Sequence[WorldWaypoint]) -> list[int]:
        """The merging module: fold ``waypoints`` seen from ``current`` into the graph.

        Returns the node ids the waypoints became (existing or new), without repeats, best score
        first. Adds the edges current <-> each of them; does not change visited state.
        """
        existing = [i for i in self.nodes if i != current]
        cur_pos = self.nodes[current].position
        kept_new: list[tuple[int, np.ndarray]] = []
        result: list[int] = []
        for wp in sorted(waypoints, key=lambda w: -float(w.score)):
            p = np.asarray(wp.position, np.float64).reshape(3)
            if not np.all(np.isfinite(p)) or np.linalg.norm(p - cur_pos) <= self.config.merge_node:
                continue
            nid, dist = self.nearest(p, existing)
            if nid is not None and dist <= self.config.merge_node:
                target = nid
            elif any(np.linalg.norm(p - q) <= self.config.merge_waypoints for _, q in kept_new):
                continue  # duplicate of a higher-scored waypoint of this update
            else:
                target = self.add_node(p)
                kept_new.append((target, p))
            if target not in result:
                result.append(target)
            self.add_edge(current, target)
        return result

    def update(self, current: int, waypoints: Sequence[WorldWaypoint] | None) -> list[int]:
        """GraphUpdate at ``current``: merge new waypoints at an unvisited node, then mark it visited.

        At a visited node ``waypoints`` is ignored (pass ``None`` to skip predicting) and the
        stored neighbours are returned. Returns the sorted neighbour ids of ``current``.
        """
        if not self.nodes[current].visited:
            self.merge(current, waypoints or [])
            self.mark_visited(current)
        return self.neighbours(current)

    def needs_waypoints(self, current: int) -> bool:
        """True when GraphUpdate at ``current`` would predict waypoints (the node is unvisited)."""
        return not self.nodes[current].visited

    # ------------------------------------------------------------------ planning

    def to_networkx(self) -> nx.Graph:
        """Undirected graph weighted by straight 3-D edge length (metres)."""
        g = nx.Graph()
        g.add_nodes_from(self.nodes)
        for a, n in self.nodes.items():
            for b in n.neighbours:
                if a < b:
                    g.add_edge(a, b, weight=float(np.linalg.norm(n.position - self.nodes[b].position)))
        return g

    def path(self, a: int, b: int) -> list[int]:
        """Shortest node sequence ``[a, ..., b]`` over the graph edges; ``[]`` when unreachable."""
        if a not in self.nodes or b not in self.nodes:
            raise KeyError(f"unknown node id in path({a}, {b})")
        try:
            return list(nx.shortest_path(self.to_networkx(), a, b, weight="weight"))
        except nx.NetworkXNoPath:
            return []

    # ------------------------------------------------------------------ text

    def topo_text(self) -> str:
        """TopoGraph: one line per visited node (first-visit order), "Place i is connected with Places j, k"."""
        lines = []
        for nid in self.visit_order:
            nb = self.neighbours(nid)
            lines.append(f"Place {nid} is connected with {_places(nb)}" if nb else f"Place {nid} has no connections")
        return "\n".join(lines) if lines else "Nothing yet."

    def visit_info_text(self, option_ids: Sequence[int]) -> str:
        """VisitInfo: "Place 4 (unvisited), Place 1 (visited)" for the current options, in their order."""
        if not option_ids:
            return "No options."
        return ", ".join(f"Place {i} ({'visited' if self.nodes[i].visited else 'unvisited'})" for i in option_ids)

    def supplementary_ids(self, current: int, option_ids: Sequence[int]) -> list[int]:
        """Unvisited nodes that are neither the current node nor a current option (backtracking targets)."""
        skip = set(option_ids) | {current}
        return [i for i in self.unvisited_ids if i not in skip]

    def supplementary_text(self, current: int, option_ids: Sequence[int],
                           image_index: Mapping[int, int] | None = None) -> str:
        """Supplementary Info: "Place 5, which is corresponding to Image 5" per node, or "Nothing yet.".

        ``image_index`` maps a node id to the index of its image in the prompt (default: the id, as
        MapGPT); a node without an image entry is listed without one.
        """
        parts = []
        for nid in self.supplementary_ids(current, option_ids):
            if image_index is None:
                parts.append(f"Place {nid}, which is corresponding to Image {nid}")
            elif nid in image_index:
                parts.append(f"Place {nid}, which is corresponding to Image {image_index[nid]}")
            else:
                parts.append(f"Place {nid}")
        return "\n".join(parts) if parts else "Nothing yet."


def trajectory_text(trajectory: Sequence[int]) -> str:
    """Trajectory: "Place 0 2 3" (visited ids in order, repeats kept)."""
    return "Place " + " ".join(str(i) for i in trajectory) if trajectory else "Nothing yet."
