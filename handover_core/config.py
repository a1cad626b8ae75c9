"""Typed configuration, the base of every layer's config: frozen pydantic models loaded
from YAML; unknown keys, wrong types and impossible values are rejected before any work
starts, with a one-line `ConfigError` naming the file and the key."""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from handover_core.errors import ConfigError


class StrictModel(BaseModel):
    """Frozen, unknown keys rejected."""

    model_config = ConfigDict(extra="forbid", frozen=True)


M = TypeVar("M", bound=BaseModel)


def _format_validation(err: ValidationError) -> str:
    parts = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "<root>"
        parts.append(f"{loc}: {e['msg']}")
    return "; ".join(parts)


def parse_config(model: type[M], data: Any, source: str = "<config>") -> M:
    """Validate a mapping against `model`; raise ConfigError naming `source`."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping, got {type(data).__name__}")
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(f"{source}: {_format_validation(err)}") from None


def read_yaml(path: Path) -> dict[str, Any]:
    """Read a YAML mapping; raise ConfigError on a missing or malformed file."""
    try:
        text = Path(path).read_text()
    except OSError as err:
        raise ConfigError(f"{path}: cannot read config ({err.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML ({err})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data


def load_section(model: type[M], path: Path | None, section: str | None = None) -> M:
    """Load `model` from a YAML file, optionally from one top-level section of it."""
    if path is None:
        return model()
    data = read_yaml(path)
    source = str(path)
    if section is not None:
        data = data.get(section, {})
        source = f"{path} [{section}]"
    return parse_config(model, data, source)


def with_overrides(cfg: M, **overrides: Any) -> M:
    """Return `cfg` with the non-None `overrides` applied and re-validated."""
    changes = {k: v for k, v in overrides.items() if v is not None}
    if not changes:
        return cfg
    merged = cfg.model_dump() | changes
    return parse_config(type(cfg), merged, "command-line options")
