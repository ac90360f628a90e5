"""The training seed as a param: null derives it from the global seed per variant (as before),
an integer is used as given, anything else is rejected naming the param."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from pipeline.params import ParamsError
from pipeline.stages.common import derived_seed
from pipeline.stages.train import variant_config

PARAMS = yaml.safe_load((Path(__file__).resolve().parents[1] / "params.yaml").read_text())


def test_null_seed_is_derived_per_variant_and_an_integer_is_used() -> None:
    p = copy.deepcopy(PARAMS)
    p["train"]["common"]["seed"] = None
    a, b = variant_config(p, "obstacle_gradient"), variant_config(p, "depth")
    assert a.seed == derived_seed(p["seed"], "train", "obstacle_gradient") % (2**31) and a.seed != b.seed
    p["train"]["common"]["seed"] = 11
    assert variant_config(p, "obstacle_gradient").seed == 11 == variant_config(p, "depth").seed
    p["train"]["common"]["seed"] = -1
    with pytest.raises(ParamsError, match="train.common.seed"):
        variant_config(p, "depth")
