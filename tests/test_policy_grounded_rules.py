"""The grounded policy's recovery and stop rules on hand-made states (no rendering).

Blocked moves are remembered and avoided, doorways are preferred while the next sub-goal is in
another room, the final-landmark shortcut stops only where the rest of the plan is consistent,
and the TopoGraph / VisitInfo switches decide which far targets exist and whether a dead end is seen.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.nav.policies.grounded import GroundedPolicy
from pipeline.nav.prompt import ActionOption, NavigatorState, PromptSwitches, allowed_targets
from pipeline.nav.topograph import TopoGraph, WorldWaypoint


def _opt(nid: int, angle_deg: float, visited: bool = False, labels=(), room="hallway", dist=2.0) -> ActionOption:
    rel = math.radians(angle_deg) % (2 * math.pi)
    return ActionOption(nid, "front", rel, dist, visited, list(labels), room)


def _state(g: TopoGraph, instr: str, step: int, cur: int, traj, options, room: str, switches=PromptSwitches()):
    st = NavigatorState(instr, step, cur, list(traj), g, options, current_room=room)
    st.targets = allowed_targets(st, switches)
    return st


def test_blocked_target_is_remembered_and_avoided():
    """The agent chose node 1 (ahead) but the walk ended short; the node was moved to where it stopped.
    At the new node the predictor offers a waypoint at the same blocked spot again: it is not taken."""
    g = TopoGraph(np.zeros(3))
    g.update(0, [WorldWaypoint(np.array([0.0, 0, 2.0]), 1.0), WorldWaypoint(np.array([2.0, 0, 0.0]), 0.9)])
    instr = "Walk into the kitchen and stop by the stove."
    pol = GroundedPolicy()
    first = _state(g, instr, 0, 0, [0], [_opt(1, 0), _opt(2, 90)], "hallway")
    assert pol.decide(first, None).action == 1  # straight ahead
    g.nodes[1].position = np.array([0.0, 0.0, 0.5])  # the navigator: blocked after 0.5 m, node moved there
    g.update(1, [WorldWaypoint(np.array([0.0, 0, 2.1]), 1.0), WorldWaypoint(np.array([1.5, 0, 1.0]), 0.9)])  # 3, 4
    second = _state(g, instr, 1, 1, [0, 1], [_opt(3, 0), _opt(4, 60), _opt(0, 180, visited=True)], "hallway")
    d = pol.decide(second, None)
    assert d.action == 4, d.thought  # 3 lies where the last move was blocked
    # a fresh policy that did not see the failed move goes straight
    fresh = GroundedPolicy()
    fresh.decide(_state(g, instr, 0, 0, [0], [_opt(1, 0), _opt(2, 90)], "hallway"), None)
    g2 = TopoGraph(np.zeros(3))
    g2.update(0, [WorldWaypoint(np.array([0.0, 0, 2.1]), 1.0), WorldWaypoint(np.array([1.5, 0, 1.0]), 0.9)])
    assert GroundedPolicy().decide(_state(g2, instr, 1, 0, [0], [_opt(1, 0), _opt(2, 60)], "hallway"), None).action == 1


def test_exit_prefers_the_option_that_shows_a_doorway():
    g = TopoGraph(np.zeros(3))
    g.update(0, [WorldWaypoint(np.array([0.0, 0, 2.0]), 1.0), WorldWaypoint(np.array([-2.0, 0, 0.0]), 0.9)])
    instr = "Leave the bedroom and stop in the hallway."
    opts = [_opt(1, 0, labels=["bed", "rug"], room="bedroom"), _opt(2, 270, labels=["door_frame"], room="bedroom")]
    assert GroundedPolicy().decide(_state(g, instr, 0, 0, [0], opts, "bedroom"), None).action == 2
    # no doorway anywhere: forward continuation decides
    opts = [_opt(1, 0, labels=["bed"], room="bedroom"), _opt(2, 270, labels=["wardrobe"], room="bedroom")]
    assert GroundedPolicy().decide(_state(g, instr, 0, 0, [0], opts, "bedroom"), None).action == 1


def _walk_to_kitchen(instr: str, room_at_2: str, labels_2=("chair",), start_room: str = "hallway"):
    """0 -> 1 (both ``start_room``) -> 2; node 2 was seen from 1 with ``labels_2``."""
    g = TopoGraph(np.zeros(3))
    g.update(0, [WorldWaypoint(np.array([0.0, 0, 2.0]), 1.0)])
    pol = GroundedPolicy()
    assert pol.decide(_state(g, instr, 0, 0, [0], [_opt(1, 0, room=start_room)], start_room), None).action == 1
    g.update(1, [WorldWaypoint(np.array([0.0, 0, 4.0]), 1.0)])
    assert pol.decide(_state(g, instr, 1, 1, [0, 1], [_opt(2, 0, labels=labels_2, room=room_at_2),
                                                    _opt(0, 180, visited=True, room=start_room)], start_room),
                      None).action == 2
    g.update(2, [WorldWaypoint(np.array([2.0, 0, 4.0]), 1.0)])
    return pol, _state(g, instr, 2, 2, [0, 1, 2], [_opt(3, 90, labels=["window"], room=room_at_2),
                                                  _opt(1, 180, visited=True, room="hallway")], room_at_2)


def test_final_landmark_shortcut_skips_unrecognised_objects_in_the_final_room():
    # "past the plant" was never recognised, but we stand in the kitchen beside the chair: stop
    pol, st = _walk_to_kitchen("Walk past the plant and stop by the chair in the kitchen.", "kitchen")
    d = pol.decide(st, None)
    assert d.action == "stop", d.thought


def test_final_landmark_shortcut_needs_the_final_room():
    # a chair in the dining room is not the kitchen's chair: keep going
    pol, st = _walk_to_kitchen("Walk past the plant and stop by the chair in the kitchen.", "dining_room")
    assert pol.decide(st, None).action != "stop"


def test_final_landmark_shortcut_respects_an_unmet_exit():
    # we never left the kitchen we started in, and the plan says to leave it first: not the final chair
    pol, st = _walk_to_kitchen("Exit the kitchen, walk past the plant and stop by the chair in the kitchen.", "kitchen",
                               start_room="kitchen")
    assert pol.decide(st, None).action != "stop"


def _dead_end():
    """0 -> 1 -> 2 (a dead end: its only option is 1, visited); 3 was seen at 0 and never visited."""
    g = TopoGraph(np.zeros(3))
    g.update(0, [WorldWaypoint(np.array([0.0, 0, 2.0]), 1.0), WorldWaypoint(np.array([-2.0, 0, 0.0]), 0.9)])  # 1, 2
    g.update(1, [WorldWaypoint(np.array([0.0, 0, 4.0]), 1.0)])  # 3
    g.update(3, [])
    return g


def test_dead_end_plans_over_the_graph_to_the_frontier_with_topograph_and_visitinfo():
    g = _dead_end()
    instr = "Find the bedroom and stop next to the bed."
    opts = [_opt(1, 180, visited=True)]
    pol = GroundedPolicy(PromptSwitches())
    st = _state(g, instr, 3, 3, [0, 1, 3], opts, "hallway")
    assert pol.remote_candidates(st) == [2]
    d = pol.decide(st, None)
    assert d.action == 2 and "graph" in d.thought  # multi-hop: 3 -> 1 -> 0 -> 2
    # the same far target is not chosen twice (no back-and-forth between far places)
    assert pol.remote_candidates(st) == []


def test_without_topograph_no_far_targets_and_without_visitinfo_no_dead_end():
    g = _dead_end()
    instr = "Find the bedroom and stop next to the bed."
    opts = [_opt(1, 180, visited=True)]
    no_topo = PromptSwitches(topo_graph=False)
    pol = GroundedPolicy(no_topo)
    st = _state(g, instr, 3, 3, [0, 1, 3], opts, "hallway", no_topo)
    assert 2 in st.targets  # the prompt still lists the Supplementary place ...
    assert pol.remote_candidates(st) == [] and pol.decide(st, None).action == 1  # ... but only options are planned
    # without VisitInfo the visited option looks like any other: no dead end is seen, the option is taken
    no_vi = PromptSwitches(visit_info=False)
    pol = GroundedPolicy(no_vi)
    st = _state(g, instr, 3, 3, [0, 1, 3], opts, "hallway", no_vi)
    assert pol.decide(st, None).action == 1


def test_visit_info_off_makes_visited_options_indistinguishable():
    g = TopoGraph(np.zeros(3))
    g.update(0, [WorldWaypoint(np.array([0.0, 0, 2.0]), 1.0), WorldWaypoint(np.array([2.0, 0, 0.0]), 0.9)])
    instr = "Find the bedroom and stop next to the bed."
    no_vi = PromptSwitches(visit_info=False)
    actions = set()
    for v1, v2 in ((False, False), (True, False), (False, True), (True, True)):
        opts = [_opt(1, 0, visited=v1), _opt(2, 90, visited=v2)]
        actions.add(GroundedPolicy(no_vi).decide(_state(g, instr, 1, 0, [0], opts, "hallway", no_vi), None).action)
    assert actions == {1}
    on = [GroundedPolicy().decide(_state(g, instr, 1, 0, [0], [_opt(1, 0, visited=True), _opt(2, 90)], "hallway"),
                                  None).action]
    assert on == [2]
