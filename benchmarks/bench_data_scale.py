"""Learning curve over the number of training houses; writes ``reports/benchmarks/data_scale.json``
and ``reports/figures/data_scale.png``.

Each point trains a variant (params.yaml ``train.common`` + ``train.variants``, the default seed)
on a seeded subset of the training table's scenes (whole houses: nodes of one house are not
independent) and scores its best checkpoint on the fixed validation table with the evaluate
stage's code (:func:`pipeline.evaluate_model.evaluate_model`, ``evaluate.decode``, scene-bootstrap
CIs). Subsets are nested (the 6-house set is inside the 12-house set ...), so the curve shows the
effect of adding houses, not of swapping them. Training seconds per point and per house are
recorded from the same run (a shared machine: compare within one run).

The default training table has 24 houses, so sizes above 24 need a larger table: build one with
``dvc exp run -S scenes.count=<n>`` (or a work folder) and pass ``--train``; the script refuses a
size larger than the table rather than repeating houses.

Usage: ``python -m benchmarks.bench_data_scale [--houses 6 12 24] [--variants obstacle_gradient depth]
[--train data/waypoints/train.parquet] [--epochs N] [--tiny]``
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq

from benchmarks.bench_seeds import bench_tables, tiny_config
from pipeline.evaluate_model import BootstrapConfig, evaluate_model
from pipeline.io import write_json
from pipeline.metrics.waypoint import HEADLINE_KEYS
from pipeline.model.decoding import DecodeConfig
from pipeline.params import build, section
from pipeline.stages.common import derived_seed, global_seed, stage_params
from pipeline.stages.train import variant_config
from pipeline.waypoint_table import read_waypoint_table

FIGURE = Path("reports/figures/data_scale.png")


def nested_scene_subsets(scene_ids: list[str], sizes: list[int], seed: int) -> dict[int, list[str]]:
    """{size: scenes}: prefixes of one seeded permutation, so every subset contains the smaller ones."""
    ids = sorted(set(scene_ids))
    for n in sizes:
        if not 1 <= n <= len(ids):
            raise SystemExit(f"--houses {n}: the training table has {len(ids)} houses (sizes must be 1..{len(ids)})")
    order = [ids[i] for i in np.random.default_rng(seed).permutation(len(ids))]
    return {n: sorted(order[:n]) for n in sizes}


def subset_table(train: Path, scenes: list[str], out: Path) -> int:
    """Rows of ``train`` whose scene is in ``scenes`` written to ``out``; returns the row count."""
    table = read_waypoint_table(train)
    sub = table.filter(pc.is_in(table["scene_id"], value_set=__import__("pyarrow").array(scenes)))
    out.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(sub, out, compression="zstd")
    return sub.num_rows


def plot_curve(results: dict[str, list[dict]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    for ax, key, label in ((axes[0], "pct_open", "%Open"), (axes[1], "avg_score", "Avg_Score")):
        for variant, points in results.items():
            x = [p["houses"] for p in points]
            y = [p[key] for p in points]
            lo = [p["ci"][key][0] for p in points]
            hi = [p["ci"][key][1] for p in points]
            ax.errorbar(x, y, yerr=[np.subtract(y, lo), np.subtract(hi, y)], marker="o", capsize=3, label=variant)
        ax.set_xscale("log", base=2)
        ax.set_xlabel("training houses")
        ax.set_ylabel(label + " (val_unseen, 95 % CI)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    from pipeline.model.train import train_predictor

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--houses", type=int, nargs="+", default=[6, 12, 24])
    ap.add_argument("--variants", nargs="+", default=["obstacle_gradient", "depth"])
    ap.add_argument("--train", default="data/waypoints/train.parquet")
    ap.add_argument("--val", default="data/waypoints/val_unseen.parquet")
    ap.add_argument("--epochs", type=int, default=None, help="default: train.common.epochs")
    ap.add_argument("--n-boot", type=int, default=1000)
    ap.add_argument("--tiny", action="store_true", help="smoke check on small synthetic tables, 1 epoch")
    ap.add_argument("--out", default="reports/benchmarks/data_scale.json")
    ap.add_argument("--figure", default=str(FIGURE))
    args = ap.parse_args(argv)
    os.environ.setdefault("OWP_NO_PROGRESS", "1")
    params = stage_params()
    decode = build(DecodeConfig, section(params, "evaluate").get("decode", {}), "evaluate.decode")
    results: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        train, val, pano_root = bench_tables(args, root)
        scene_ids = read_waypoint_table(train)["scene_id"].to_pylist()
        subsets = nested_scene_subsets(scene_ids, sorted(args.houses), derived_seed(global_seed(params), "data_scale"))
        for v in args.variants:
            base = variant_config(params, v)
            epochs = 1 if args.tiny else (args.epochs or base.epochs)
            points = []
            for n, scenes in subsets.items():
                table = root / "tables" / f"train_{n}.parquet"
                rows = subset_table(train, scenes, table)
                cfg = dataclasses.replace(base, epochs=epochs, csv_dir=str(root / "csv"),
                                          data=dataclasses.replace(base.data, panorama_root=str(pano_root)))
                if args.tiny:
                    cfg = tiny_config(cfg)
                t0 = time.perf_counter()
                res = train_predictor(cfg, table, val, root / "models" / f"{v}_{n}", f"sqlite:///{root / 'mlflow.db'}",
                                      f"data_scale:{v}:{n}")
                seconds = time.perf_counter() - t0
                m = evaluate_model(res["best_ckpt"], val, decode=decode, boot=BootstrapConfig(n_boot=args.n_boot),
                                   panorama_root=pano_root)
                points.append({"houses": n, "train_nodes": rows, "train_seconds": round(seconds, 1),
                               "train_seconds_per_house": round(seconds / n, 2), "best_epoch": res["metrics"].get("epoch"),
                               **{k: m[k] for k in HEADLINE_KEYS},
                               "ci": {k: [m["ci_cluster"][k]["low"], m["ci_cluster"][k]["high"]] for k in HEADLINE_KEYS},
                               "ci_unit": m["cluster_unit"]})
                results[v] = points
                write_json(Path(args.out), _report(args, decode, subsets, results, complete=False))
                print(v, n, {k: round(float(m[k]), 3) for k in HEADLINE_KEYS}, f"{seconds:.0f} s")
    write_json(Path(args.out), _report(args, decode, subsets, results, complete=True))
    plot_curve(results, Path(args.figure))


def _report(args: argparse.Namespace, decode: DecodeConfig, subsets: dict[int, list[str]], results: dict,
            complete: bool) -> dict:
    import torch

    return {"tiny_smoke_check": bool(args.tiny), "train": str(args.train), "val": str(args.val),
            "decode": dataclasses.asdict(decode), "subsets": {str(k): v for k, v in subsets.items()},
            "variants": results, "complete": complete, "torch_threads": torch.get_num_threads(),
            "note": "nested seeded subsets of the training houses; val table fixed; CIs: scene bootstrap; "
                    "seconds on a shared machine (compare within this run)"}


if __name__ == "__main__":
    main()
