"""The paper's low-level waypoint controller: turn in turn units, then 0.25 m forward steps.

:func:`go_to` drives a :class:`pipeline.nav.env.NavEnv` toward a target point:

1. If the horizontal distance to the target is below ``tolerance`` (default half a forward
   step), it is reached.
2. Turn toward the target in the shorter direction, ``round(error / turn)`` turn actions, so
   the residual heading error is at most half a turn unit (7.5 deg r2r_ce, 15 deg rxr_ce).
3. One forward step, then back to 1. After the first step the heading is re-aimed (again to
   the nearest turn unit) only when the current line would pass the target farther than
   ``tolerance`` or the target lies behind, which keeps long legs on line without zig-zags.
4. Recovery when blocked: a forward step that collides without bringing the agent at least
   ``min_progress`` closer starts a bounded sweep: aim ``+1, -1, +2, -2, ...`` turn units off
   the target bearing and step; the first step that makes progress ends the sweep. After
   ``max_recoveries`` failed tries in a row it gives up (``reached=False``).

Every action goes through ``env.step`` (so the env records every position); the controller
never calls STOP and never exceeds ``max_actions`` or the env's step budget.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from pipeline.conventions import direction_to_heading, wrap_angle


@dataclasses.dataclass
class ControllerResult:
    """Outcome of one :func:`go_to`."""

    reached: bool
    actions: list[str]
    collided_steps: int  # forward steps whose collision flag was set
    final_distance: float  # horizontal metres from the target at the end
    reason: str  # "reached" | "blocked" | "max_actions" | "budget"


def _signed(angle: float) -> float:
    """Wrap radians to [-pi, pi)."""
    return float(wrap_angle(angle + math.pi) - math.pi)


def _horizontal(a: np.ndarray, b: np.ndarray) -> float:
    return float(math.hypot(b[0] - a[0], b[2] - a[2]))


def turns_toward(heading: float, target_heading: float, turn: float) -> int:
    """Signed number of turn units (+ right, - left) that brings ``heading`` closest to
    ``target_heading`` the shorter way (ties turn right)."""
    err = _signed(target_heading - heading)
    return int(math.floor(err / turn + 0.5))


def go_to(
    env,
    target: np.ndarray,
    max_actions: int = 200,
    tolerance: float | None = None,
    max_recoveries: int = 6,
    min_progress: float = 0.05,
) -> ControllerResult:
    """Walk ``env``'s agent to ``target`` (3,) world point; see the module docstring."""
    target = np.asarray(target, np.float64).reshape(3)
    step = float(env.embodiment.forward_step)
    tol = step / 2.0 if tolerance is None else float(tolerance)
    turn = env.turn
    actions: list[str] = []
    collided = 0
    recover = 0  # failed recovery tries in a row (0 = not recovering)
    state = {"reason": None}

    def act(a: str):
        if env.done:
            state["reason"] = "budget"
            return None
        if len(actions) >= max_actions:
            state["reason"] = "max_actions"
            return None
        actions.append(a)
        return env.step(a)

    def aim(bearing: float) -> bool:
        n = turns_toward(env.heading, bearing, turn)
        for _ in range(abs(n)):
            if act("turn_right" if n > 0 else "turn_left") is None:
                return False
        return True

    while True:
        pos = env.position
        dist = _horizontal(pos, target)
        if dist < tol:
            return ControllerResult(True, actions, collided, dist, "reached")
        bearing = float(direction_to_heading(target[0] - pos[0], target[2] - pos[2]))
        if recover:
            k = (recover + 1) // 2
            if not aim(bearing + (k if recover % 2 == 1 else -k) * turn):
                break
        else:
            err = _signed(bearing - env.heading)
            # Re-aim after the first step only when the current line would miss the target by
            # more than the tolerance (or it lies behind): fewer needless zig-zags.
            if (not actions or abs(err) > math.pi / 2 or dist * abs(math.sin(err)) > tol) and not aim(bearing):
                break
        res = act("move_forward")
        if res is None:
            break
        new_dist = _horizontal(res.position, target)
        progress = dist - new_dist
        if res.collided:
            collided += 1
        if res.collided and progress < min_progress:
            recover += 1
            if recover > max_recoveries:
                return ControllerResult(False, actions, collided, new_dist, "blocked")
        else:
            recover = 0
    pos = env.position
    return ControllerResult(False, actions, collided, _horizontal(pos, target), state["reason"] or "budget")
