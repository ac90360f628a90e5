"""Typed, validated ``params.yaml`` sections.

Each library module defines a frozen dataclass for its settings; :func:`build` turns the
matching ``params.yaml`` section into it, rejecting unknown keys, missing keys and wrong types
with a message that names ``params.yaml``, the dotted key and what was expected.
"""

from __future__ import annotations

import copy
import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")
PARAMS_FILE = Path("params.yaml")


class ParamsError(ValueError):
    """An invalid parameter: the message names the file, the dotted key and the expectation."""


def load_params(path: str | Path = PARAMS_FILE) -> dict[str, Any]:
    """Read the whole params file (a mapping of sections)."""
    p = Path(path)
    if not p.is_file():
        raise ParamsError(f"params file not found: {p}")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ParamsError(f"{p} is not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ParamsError(f"{p}: expected a mapping of sections at top level, got {type(data).__name__}")
    return data


def deep_merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """``override`` on top of ``base``, recursively for nested mappings (neither is modified)."""
    out = copy.deepcopy(base)
    for k, v in override.items():
        out[k] = deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out


def section(params: dict[str, Any], name: str, source: str = str(PARAMS_FILE)) -> dict[str, Any]:
    """One top-level section; missing or non-mapping sections raise :class:`ParamsError`."""
    if name not in params:
        raise ParamsError(f"{source}: missing section '{name}'")
    value = params[name]
    if not isinstance(value, dict):
        raise ParamsError(f"{source}: section '{name}' must be a mapping, got {type(value).__name__}")
    return value


def _check(value: Any, tp: Any, key: str, source: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _check(value, a, key, source)
            except ParamsError as exc:
                errors.append(str(exc))
        raise ParamsError(f"{source}: {key}: expected {tp}, got {value!r}")
    if origin is typing.Literal:
        if value not in args:
            raise ParamsError(f"{source}: {key}: expected one of {list(args)}, got {value!r}")
        return value
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ParamsError(f"{source}: {key}: expected a list, got {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ParamsError(f"{source}: {key}: expected {len(args)} values, got {len(value)}")
            return tuple(_check(v, a, f"{key}[{i}]", source) for i, (v, a) in enumerate(zip(value, args)))
        inner = args[0] if args else Any
        out = [_check(v, inner, f"{key}[{i}]", source) for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if origin is dict:
        if not isinstance(value, dict):
            raise ParamsError(f"{source}: {key}: expected a mapping, got {value!r}")
        return dict(value)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ParamsError(f"{source}: {key}: expected a mapping, got {value!r}")
        return build(tp, value, key, source)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamsError(f"{source}: {key}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamsError(f"{source}: {key}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ParamsError(f"{source}: {key}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ParamsError(f"{source}: {key}: expected a string, got {value!r}")
        return value
    return value


def build(cls: type[T], values: dict[str, Any], prefix: str, source: str = str(PARAMS_FILE)) -> T:
    """Build dataclass ``cls`` from a mapping, validating keys and types.

    Fields with defaults may be omitted. ``prefix`` is the dotted path used in messages.
    A dataclass may define ``validate(self) -> None`` raising ``ValueError`` for range checks;
    its message is re-raised as :class:`ParamsError` with the prefix.
    """
    if not isinstance(values, dict):
        raise ParamsError(f"{source}: {prefix}: expected a mapping, got {values!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ParamsError(f"{source}: {prefix}: unknown key(s) {unknown}; expected some of {sorted(fields)}")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in values:
            kwargs[name] = _check(values[name], hints[name], key, source)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:  # type: ignore[misc]
            raise ParamsError(f"{source}: missing key {key}")
    obj = cls(**kwargs)
    validate = getattr(obj, "validate", None)
    if callable(validate):
        try:
            validate()
        except ValueError as exc:
            raise ParamsError(f"{source}: {prefix}: {exc}") from exc
    return obj


@dataclasses.dataclass(frozen=True)
class Embodiment:
    """Agent and sensor settings (metres, degrees), from the VLN-CE task configs."""

    name: str
    agent_height: float
    agent_radius: float
    camera_height: float
    hfov: float
    depth_width: int
    depth_height: int
    min_depth: float
    max_depth: float
    rgb_width: int
    rgb_height: int
    turn_angle: float
    forward_step: float
    allow_sliding: bool
    max_climb: float = 0.2
    max_slope: float = 45.0

    def validate(self) -> None:
        for k in ("agent_height", "agent_radius", "camera_height", "hfov", "max_depth", "forward_step", "turn_angle"):
            if getattr(self, k) <= 0:
                raise ValueError(f"{k} must be > 0, got {getattr(self, k)}")
        if not 0 <= self.min_depth < self.max_depth:
            raise ValueError(f"need 0 <= min_depth < max_depth, got {self.min_depth}, {self.max_depth}")
        if not 0 < self.hfov < 180:
            raise ValueError(f"hfov must be in (0, 180) degrees, got {self.hfov}")
        if self.camera_height > self.agent_height + 1e-9:
            raise ValueError("camera_height must not exceed agent_height")


def embodiment(params: dict[str, Any], source: str = str(PARAMS_FILE)) -> Embodiment:
    """The active embodiment preset: ``embodiment.preset`` chooses one of ``embodiment.presets``."""
    sec = section(params, "embodiment", source)
    preset = sec.get("preset")
    presets = sec.get("presets")
    if not isinstance(presets, dict) or not presets:
        raise ParamsError(f"{source}: embodiment.presets must be a non-empty mapping")
    if preset not in presets:
        raise ParamsError(f"{source}: embodiment.preset: expected one of {sorted(presets)}, got {preset!r}")
    return build(Embodiment, {"name": preset, **presets[preset]}, f"embodiment.presets.{preset}", source)
