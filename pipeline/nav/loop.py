"""One episode of a low-level agent -> :class:`EpisodeResult` (defined in ``env.py``, re-exported here)."""

from __future__ import annotations

import numpy as np

from pipeline.nav.env import EpisodeResult, NavEnv

__all__ = ["EpisodeResult", "run_episode"]


def run_episode(env: NavEnv, episode, agent, rng: np.random.Generator | None = None) -> EpisodeResult:
    """Reset ``env`` at the episode's start pose, let ``agent`` act, end with STOP if it did not.

    ``episode`` needs ``episode_id``, ``start_position``, ``start_heading`` and ``goal_position``
    (:class:`pipeline.nav.episodes.Episode`); ``agent`` has ``name`` and ``run(env, episode, rng)``
    (``pipeline/nav/agents.py``). ``extra`` of the result holds ``agent`` and the agent's facts.
    """
    env.reset(np.asarray(episode.start_position, np.float64), float(episode.start_heading))
    info = agent.run(env, episode, rng) or {}
    if not env.done:
        env.step("stop")
    return env.result(str(episode.episode_id), agent=getattr(agent, "name", type(agent).__name__), **info)
