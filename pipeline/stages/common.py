"""Small helpers shared by the stage modules (params, seeds, progress, summaries)."""

from __future__ import annotations

import hashlib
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


def _key_path_words(keys: tuple[int | str, ...]) -> list[int]:
    """Four 32-bit words of a BLAKE2b digest of the whole key path (type-tagged, length-prefixed)."""
    h = hashlib.blake2b(digest_size=16)
    for k in keys:
        if isinstance(k, bool) or not isinstance(k, (int, str)):
            raise TypeError(f"derived_seed: key {k!r} must be an int or a str, got {type(k).__name__}")
        data = (b"i" + str(k).encode()) if isinstance(k, int) else (b"s" + k.encode("utf-8"))
        h.update(len(data).to_bytes(8, "little") + data)
    digest = h.digest()
    return [int.from_bytes(digest[i:i + 4], "little") for i in range(0, 16, 4)]


def derived_seed(seed: int, *keys: int | str) -> int:
    """A 32-bit seed derived from the global seed and a path of keys (stable across runs).

    Every key (int or str) counts in full: the path is hashed with BLAKE2b (UTF-8 strings, ints
    by their decimal text, each tagged with its type and length), so ``("ab",)``, ``("a", "b")``,
    ``(0,)`` and ``("0",)`` all differ. Digest words and ``seed`` feed ``np.random.SeedSequence``.
    """
    ints = [int(seed), len(keys)] + _key_path_words(keys)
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
