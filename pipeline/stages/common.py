"""Small helpers shared by the stage modules (params, seeds, progress, summaries)."""

from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager
from typing import Any, Iterable, Iterator, TypeVar

import numpy as np

from pipeline.params import ParamsError, load_params

T = TypeVar("T")


def stage_params(path: str = "params.yaml") -> dict[str, Any]:
    """The whole params file; the stage then validates the sections it uses."""
    return load_params(path)


def global_seed(params: dict[str, Any]) -> int:
    """The shared ``seed`` (a non-negative integer) every random choice derives from."""
    seed = params.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParamsError(f"params.yaml: seed: expected a non-negative integer, got {seed!r}")
    return seed


def derived_seed(seed: int, *keys: int | str) -> int:
    """A 32-bit seed derived from the global seed and a path of keys (stable across runs)."""
    ints = [seed] + [k if isinstance(k, int) else int.from_bytes(str(k).encode()[:8].ljust(8, b"\0"), "little") for k in keys]
    return int(np.random.SeedSequence(ints).generate_state(1)[0])


def progress(items: Iterable[T], desc: str, total: int | None = None) -> Iterator[T]:
    """tqdm progress on stderr (quiet when OWP_NO_PROGRESS is set)."""
    from tqdm import tqdm

    disable = bool(os.environ.get("OWP_NO_PROGRESS"))
    yield from tqdm(items, desc=desc, total=total, disable=disable, mininterval=1.0, file=sys.stderr, dynamic_ncols=True)


@contextmanager
def timed(label: str) -> Iterator[dict[str, float]]:
    out: dict[str, float] = {}
    t0 = time.perf_counter()
    try:
        yield out
    finally:
        out["seconds"] = time.perf_counter() - t0


def print_summary(title: str, rows: dict[str, Any]) -> None:
    """A short end-of-stage summary on stdout."""
    print(f"== {title} ==")
    for k, v in rows.items():
        if isinstance(v, float):
            v = f"{v:.4g}"
        print(f"  {k}: {v}")
