"""Typed configuration: YAML files read into dataclasses.

`load_config(MyConfig, "soil_train.yaml", overrides={"dt": 1e-3})` reads the YAML, merges it
over the dataclass defaults with OmegaConf's structured configs (which reject unknown keys
and ill-typed values) and returns a real instance of the dataclass, so `__post_init__`
validation (negative masses, NaNs, impossible ranges) runs too. Every failure is raised as
`ConfigError` with the offending key and file in the message.
"""
from __future__ import annotations

import math
import os
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Any, Mapping, Type, TypeVar

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

T = TypeVar("T")

#: The repository's `configs/` folder (override with the LHD_CONFIG_DIR environment variable).
CONFIG_DIR = Path(os.environ.get("LHD_CONFIG_DIR", Path(__file__).resolve().parent.parent / "configs"))


class ConfigError(ValueError):
    """A configuration value or key is wrong; the message names it."""


def config_path(name: str | os.PathLike) -> Path:
    """Resolve a config name: an existing path, else a file in CONFIG_DIR (".yaml" optional)."""
    p = Path(name)
    if p.exists():
        return p
    for cand in (CONFIG_DIR / p, CONFIG_DIR / f"{p}.yaml"):
        if cand.exists():
            return cand
    raise ConfigError(f"config file not found: {name!s} (looked in {CONFIG_DIR})")


def load_config(cls: Type[T], source: str | os.PathLike | Mapping[str, Any] | None = None,
                overrides: Mapping[str, Any] | None = None, section: str | None = None) -> T:
    """Build a `cls` instance from defaults <- YAML file (or mapping) <- overrides.

    `section` picks one top-level key of the YAML file (for files holding several configs).
    """
    where = "defaults"
    try:
        schema = OmegaConf.structured(cls)
        layers = [schema]
        if source is not None:
            if isinstance(source, Mapping):
                data, where = dict(source), "mapping"
            else:
                path = config_path(source)
                where = str(path)
                data = OmegaConf.to_container(OmegaConf.load(path), resolve=True) or {}
            if section is not None:
                if section not in data:
                    raise ConfigError(f"{where}: missing section '{section}'")
                data = data[section]
            layers.append(OmegaConf.create(data))
        if overrides:
            layers.append(OmegaConf.create(dict(overrides)))
        merged = OmegaConf.merge(*layers)
        obj = OmegaConf.to_object(merged)
    except ConfigError:
        raise
    except OmegaConfBaseException as e:  # unknown key, wrong type, missing value
        key = getattr(e, "full_key", None)
        msg = str(e.msg if hasattr(e, "msg") else e).strip().splitlines()[0]  # OmegaConf appends its context lines
        valid = _valid_keys(cls, str(key or ""))
        hint = f" (valid keys there: {', '.join(valid)})" if valid and "not in" in msg else ""
        raise ConfigError(f"{cls.__name__} config ({where}): bad key '{key}': {msg}{hint}") from None
    except (TypeError, ValueError) as e:  # raised by __post_init__ validation
        raise ConfigError(f"{cls.__name__} config ({where}): {e}") from None
    return obj  # type: ignore[return-value]


def _valid_keys(cls: type, full_key: str) -> list[str]:
    """The field names of the dataclass that holds the last part of a dotted key (for an unknown key's
    message); [] where the path does not lead through dataclasses."""
    import typing
    for name in [p for p in full_key.split(".") if p][:-1]:
        try:
            cls = typing.get_type_hints(cls).get(name)
        except Exception:
            return []
        if not (isinstance(cls, type) and is_dataclass(cls)):
            return []
    return [f.name for f in fields(cls)] if is_dataclass(cls) else []


def check_finite(obj: Any, prefix: str = "") -> None:
    """Raise ValueError naming the first NaN/inf float field of a (nested) dataclass."""
    for f in fields(obj):
        v = getattr(obj, f.name)
        name = f"{prefix}{f.name}"
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"'{name}' must be finite, got {v}")
        if is_dataclass(v):
            check_finite(v, name + ".")
        if isinstance(v, (list, tuple)):
            for i, x in enumerate(v):
                if isinstance(x, float) and not math.isfinite(x):
                    raise ValueError(f"'{name}[{i}]' must be finite, got {x}")
                if is_dataclass(x):
                    check_finite(x, f"{name}[{i}].")


def require(cond: bool, msg: str) -> None:
    """Validation helper for __post_init__: raise ValueError(msg) unless cond."""
    if not cond:
        raise ValueError(msg)


def parse_overrides(items) -> dict:
    """Command-line overrides `["a.b=1", "c=x"]` -> nested dict `{"a": {"b": 1}, "c": "x"}`,
    values parsed as YAML (a value that is not valid YAML stays a string)."""
    import yaml

    out: dict = {}
    for it in items:
        if "=" not in it:
            raise ConfigError(f"override '{it}' must look like key=value")
        key, val = it.split("=", 1)
        try:
            value = yaml.safe_load(val)
        except yaml.YAMLError:
            value = val
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override '{it}': '{p}' is already set to a value")
        node[parts[-1]] = value
    return out
