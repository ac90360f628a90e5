"""Navigable space of a scene for one embodiment: the single source of open space.

CONTRACT (implementation in progress; signatures are fixed, other modules code against them).

A multi-level height field built by vertical ray casting on a regular (x, z) grid of
``cell_size`` metres (y-up world). Each grid cell holds up to ``max_layers`` walkable floor
surfaces (heights in metres); a surface is walkable when its slope is at most ``max_slope``
and it has ``agent_height`` of headroom. Neighbouring surfaces connect when their heights
differ by at most ``max_climb`` (steps, stairs, ramps). Surfaces nearer than ``agent_radius``
to a ledge, wall or drop are eroded; components smaller than ``min_component_area`` m^2 are
dropped (table tops, beds). All point arguments are world ``[x, y, z]`` foot positions.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from pipeline.scenes.mesh import SceneMesh


@dataclasses.dataclass(frozen=True)
class NavConfig:
    """Settings (metres, degrees). Agent values come from the embodiment preset."""

    agent_height: float = 1.5
    agent_radius: float = 0.1
    max_climb: float = 0.2
    max_slope: float = 45.0
    cell_size: float = 0.05
    max_layers: int = 4
    min_component_area: float = 4.0
    require_ceiling: bool = False  # drop surfaces with nothing above them (roofs) when true


class NavigabilityModel:
    """Walkable surfaces of one scene; see the module docstring for the model."""

    config: NavConfig

    @classmethod
    def build(cls, mesh: SceneMesh, config: NavConfig, nthreads: int = 0) -> "NavigabilityModel":
        """Ray-cast the mesh and build the model."""
        raise NotImplementedError

    def save(self, path: str | Path) -> None:
        """Write the model to an ``.npz`` atomically."""
        raise NotImplementedError

    @classmethod
    def load(cls, path: str | Path) -> "NavigabilityModel":
        """Read a model written by :meth:`save` (InputError on a missing or bad file)."""
        raise NotImplementedError

    def snap(self, points: np.ndarray, max_vertical: float = 0.5) -> np.ndarray:
        """Nearest walkable (not necessarily navigable) floor point below/around each point.

        (..., 3) -> (..., 3); rows are NaN where no surface lies within ``max_vertical``.
        """
        raise NotImplementedError

    def is_navigable(self, points: np.ndarray, max_vertical: float = 0.5) -> np.ndarray:
        """(..., 3) -> (...,) bool: a navigable (eroded, kept-component) surface lies under the
        point within ``max_vertical`` metres."""
        raise NotImplementedError

    def navigable_points(self) -> np.ndarray:
        """(P, 3) floor points at the centres of all navigable cells/layers."""
        raise NotImplementedError

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) -> (...,) horizontal distance (m) to the nearest non-navigable cell on the
        same surface (0 where not navigable)."""
        raise NotImplementedError

    def segments_traversable(self, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """(K, 3), (K, 3) -> (K,) bool: the agent can walk the straight ground-plane segment,
        staying on navigable surfaces and never climbing more than ``max_climb`` between
        neighbouring samples (so stairs and ramps pass, walls and drops do not)."""
        raise NotImplementedError

    def first_collision_distance(
        self, origin: np.ndarray, headings: np.ndarray, step: float = 0.25, max_steps: int = 12
    ) -> np.ndarray:
        """DC-VLN open space: walk straight from ``origin`` along each heading (radians,
        clockwise from +z, see conventions) in ``step`` m moves with sliding off; return the
        horizontal distance at which the agent is stopped (first non-traversable point along
        the line), or ``inf`` when all ``max_steps`` moves succeed. (R,) -> (R,) float64."""
        raise NotImplementedError

    def geodesic_distance(self, source: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """(3,), (K, 3) -> (K,) shortest walking distance in metres over navigable surfaces
        (stairs included); ``inf`` where unreachable or off the navigable space."""
        raise NotImplementedError

    def shortest_path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """(P, 3) polyline of floor points from start to goal; empty (0, 3) if unreachable."""
        raise NotImplementedError

    def components(self, points: np.ndarray) -> np.ndarray:
        """(K, 3) -> (K,) int connected-component id of the navigable surface under each point
        (-1 where not navigable)."""
        raise NotImplementedError

    def try_step(
        self, position: np.ndarray, heading: float, distance: float, allow_sliding: bool
    ) -> tuple[np.ndarray, bool]:
        """Move the agent ``distance`` m along ``heading``; returns (new foot position, collided).
        Without sliding it stops at the first blocked point; with sliding it moves along the
        blocking boundary (Habitat-like)."""
        raise NotImplementedError

    def topdown(self) -> dict:
        """Arrays for top-down figures: ``{"extent": [x0, x1, z0, z1], "navigable": (H, W) bool
        (any layer), "height": (H, W) float (highest navigable floor, NaN none), "walkable":
        (H, W) bool (any walkable surface)}``."""
        raise NotImplementedError
