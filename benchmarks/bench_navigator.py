"""Navigator wall time per episode and per high-level step, split into render, obstacle map,
prediction, prompt building, policy and walking (the step log's timings).

Two configurations on the same generated episodes of small procedural houses (r2r_ce embodiment
from params.yaml, waypoint source: the exported predictor when present, else the learning-free
reference):

* ``grounded``: the offline policy (no RGB, ORACLE semantic pass for its labels);
* ``mllm_local``: what an MLLM policy costs on this side of the API: RGB views with ids drawn, the
  full prompt with base64 JPEG images, no semantic pass; the decision is scripted (first
  unvisited option, stop after 8 decisions), so the API's latency is not part of it.

Writes ``reports/benchmarks/navigator.json``. Run: ``python benchmarks/bench_navigator.py``
(about 2-3 minutes on 2 cores).
"""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))

from example_prompt import build_world  # noqa: E402

from pipeline.io import write_json  # noqa: E402
from pipeline.nav.env import NavEnv  # noqa: E402
from pipeline.nav.navigator import navigator_settings, run_navigator_episode  # noqa: E402
from pipeline.nav.policies.base import Decision  # noqa: E402
from pipeline.nav.policies.grounded import GroundedPolicy  # noqa: E402
from pipeline.nav.waypoint_sources import SourceConfig, make_waypoint_source  # noqa: E402
from pipeline.params import embodiment, load_params, section  # noqa: E402
from pipeline.render import RenderConfig  # noqa: E402

OUT = Path("reports/benchmarks/navigator.json")
PHASES = ("render", "obstacle_map", "prediction", "prompt", "policy", "walking")


class FirstUnvisited:
    """Scripted stand-in for an MLLM: needs the images, not the oracle labels."""

    name = "scripted_first_unvisited"
    needs_images = True
    needs_semantics = False

    def __init__(self, stop_after: int = 8) -> None:
        self.stop_after = stop_after

    def decide(self, state, prompt):
        if state.step >= self.stop_after or not state.options:
            return Decision("stop", "scripted stop")
        o = next((o for o in state.options if not o.visited), state.options[0])
        return Decision(o.node_id, "scripted")


def main() -> None:
    params = load_params()
    nav_cfg, src_cfg, switches, prompt_cfg = navigator_settings(section(params, "nav"))
    body = embodiment(params)
    if src_cfg.waypoint_source != "predictor" or not Path(src_cfg.predictor_path).is_file():
        src_cfg = SourceConfig(waypoint_source="reference")
    source = make_waypoint_source(src_cfg, body)
    worlds = []
    for seed in (21, 22):
        scene, _ = build_world(params, seed)
        from pipeline.graph import GraphConfig, generate_graph
        from pipeline.nav.episode_gen import EpisodeGenConfig, generate_episodes
        from pipeline.params import build

        gcfg = build(GraphConfig, {"max_climb": body.max_climb, **section(params, "graphs")["generate"]}, "graphs.generate")
        rng = np.random.default_rng(seed)
        eps = generate_episodes(generate_graph(scene.nav, gcfg, rng), scene, EpisodeGenConfig(), rng, 2)
        worlds.append((scene, eps))
    results = {}
    for label, make_policy in (("grounded", lambda: GroundedPolicy(switches)), ("mllm_local", FirstUnvisited)):
        per_episode, steps_all = [], []
        for scene, eps in worlds:
            for ep in eps:
                env = NavEnv(scene, body, render_config=RenderConfig(rgb=True, nthreads=0))
                t0 = time.perf_counter()
                res, steps = run_navigator_episode(env, ep, make_policy(), source, nav_cfg, switches, None, prompt_cfg)
                per_episode.append({"episode": ep.episode_id, "seconds": time.perf_counter() - t0,
                                    "decisions": len(steps), "low_level_steps": res.steps,
                                    "images_per_prompt": float(np.mean([s["images"] for s in steps]))})
                steps_all.extend(steps)
        mean_step = {k: float(np.mean([s["timings"][k] for s in steps_all])) for k in PHASES}
        predicting = [s for s in steps_all if s["num_waypoints"] is not None]
        results[label] = {
            "episodes": len(per_episode),
            "steps": len(steps_all),
            "seconds_per_episode": float(np.mean([e["seconds"] for e in per_episode])),
            "seconds_per_step": float(sum(mean_step.values())),
            "mean_step_seconds_by_phase": mean_step,
            "mean_predicting_step_seconds_by_phase": {k: float(np.mean([s["timings"][k] for s in predicting]))
                                                      for k in PHASES} if predicting else {},
            "per_episode": per_episode,
        }
        print(label, {k: round(v, 3) for k, v in mean_step.items()}, flush=True)
    write_json(OUT, {"waypoint_source": source.name, "embodiment": body.name, "cpu": platform.processor() or platform.machine(),
                     "note": "2 procedural houses x 2 generated episodes; machine shared with other jobs",
                     "results": results})
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
