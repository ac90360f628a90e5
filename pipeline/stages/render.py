"""Stage ``render``: depth (+RGB) panoramas at every graph node -> data/panoramas/<scene>.arrow.

Scenes are rendered in parallel by ``render.workers`` processes; each process streams its
scene node by node into one file (never more than one scene in memory per worker).
"""

from __future__ import annotations

import dataclasses
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from pipeline.graph import read_graphs
from pipeline.io import atomic_path, write_json
from pipeline.panorama_store import PanoramaWriter, panorama_path
from pipeline.params import Embodiment, build, embodiment, section
from pipeline.render import PanoramaRenderer, RenderConfig
from pipeline.scenes.index import read_index
from pipeline.scenes.mesh import load_scene
from pipeline.stages.common import print_summary, progress, stage_params, timed

PANORAMA_DIR = Path("data/panoramas")
GRAPHS_DIR = Path("data/graphs")


@dataclasses.dataclass(frozen=True)
class RenderStage:
    workers: int = 1
    node_heading: float = 0.0  # radians; DC-VLN renders every node at heading 0 (+z)
    renderer: RenderConfig = RenderConfig()

    def validate(self) -> None:
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")


def render_scene(scene_folder: str, scene_id: str, nodes: dict[str, list[float]], body: Embodiment,
                 cfg: RenderConfig, heading: float, out_path: str) -> dict:
    """Render every node of one scene into one panorama file; returns timing counts."""
    import time

    t0 = time.perf_counter()
    renderer = PanoramaRenderer(load_scene(scene_folder), body, cfg)
    rgb_shape = (12, body.rgb_height, body.rgb_width, 3) if cfg.rgb else None
    with PanoramaWriter(out_path, scene_id, (12, body.depth_height, body.depth_width), rgb_shape,
                        info={"embodiment": dataclasses.asdict(body)}) as writer:
        for node_id, pos in nodes.items():
            pano = renderer.render(np.asarray(pos, np.float64), heading)
            writer.add(node_id, np.asarray(pos, np.float32), heading, pano.depth, pano.rgb)
    return {"scene_id": scene_id, "nodes": len(nodes), "seconds": time.perf_counter() - t0}


def main() -> None:
    params = stage_params()
    stage = build(RenderStage, section(params, "render"), "render")
    body = embodiment(params)
    entries = {e.scene_id: e for e in read_index()}
    jobs = []
    for split_file in sorted(GRAPHS_DIR.glob("*.json")):
        for scene_id, graph in read_graphs(split_file).items():
            jobs.append((scene_id, {nid: list(map(float, p)) for nid, p in graph.nodes.items()}))
    cores = os.cpu_count() or 1
    cfg = dataclasses.replace(stage.renderer, nthreads=stage.renderer.nthreads or max(1, cores // stage.workers))
    results = []
    with timed("render") as t, atomic_path(PANORAMA_DIR) as tmp:
        tmp.mkdir(parents=True)
        args = [(str(entries[s].folder), s, nodes, body, cfg, stage.node_heading, str(panorama_path(tmp, s)))
                for s, nodes in jobs]
        if stage.workers == 1:
            for a in progress(args, "render", len(args)):
                results.append(render_scene(*a))
        else:
            with ProcessPoolExecutor(max_workers=stage.workers) as pool:
                futures = [pool.submit(render_scene, *a) for a in args]
                for f in progress(futures, "render", len(futures)):
                    results.append(f.result())
        # Node counts only: timings go to stdout so the output stays byte-identical across runs.
        write_json(tmp / "summary.json", {"scenes": [{k: r[k] for k in ("scene_id", "nodes")} for r in results]})
    nodes = sum(r["nodes"] for r in results)
    print_summary("render", {"scenes": len(results), "nodes": nodes, "workers": stage.workers,
                             "nodes per second": nodes / max(t["seconds"], 1e-9), "seconds": t["seconds"]})


if __name__ == "__main__":
    main()
