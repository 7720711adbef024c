"""Typed configuration: pydantic models with defaults, YAML partial overrides, unknown keys rejected.

Each part owns its section (``synth/config.py``, ``gt/config.py``, ...); :class:`Config` composes them.
A YAML file only needs the keys it changes::

    gt:
      window: 5
    train:
      steps: 200

The resolved config is printed by ``denserradar config show`` and saved (``config.yaml`` + a content
hash) into every output folder and checkpoint.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from denserradar.errors import ConfigError

M = TypeVar("M", bound=BaseModel)


class StrictModel(BaseModel):
    """Base of every config section: unknown keys are errors, values are validated on assignment."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, protected_namespaces=())


def deep_merge(base: dict, override: dict) -> dict:
    """Recursively merge ``override`` into a copy of ``base`` (dicts merge, everything else replaces)."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def read_yaml(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: invalid YAML ({exc})") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data


def load_config(model: type[M], path: str | Path | None = None, overrides: dict | None = None) -> M:
    """Defaults of ``model``, then the YAML file at ``path``, then ``overrides`` (a nested dict)."""
    data: dict[str, Any] = {}
    if path is not None:
        data = deep_merge(data, read_yaml(path))
    if overrides:
        data = deep_merge(data, overrides)
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        where = f"{path}: " if path is not None else ""
        problems = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors())
        raise ConfigError(f"{where}invalid config: {problems}") from exc


def to_yaml(cfg: BaseModel) -> str:
    return yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)


def config_hash(cfg: BaseModel | dict) -> str:
    """16-hex content hash of a config (stable across key order)."""
    data = cfg.model_dump(mode="json") if isinstance(cfg, BaseModel) else cfg
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def save_config(cfg: BaseModel, folder: str | Path, name: str = "config.yaml") -> str:
    """Write the resolved config into ``folder`` (atomically); returns its hash."""
    from denserradar.io.atomic import write_text

    h = config_hash(cfg)
    write_text(Path(folder) / name, f"# config hash: {h}\n" + to_yaml(cfg))
    return h


def _sections() -> dict[str, type[BaseModel]]:
    from denserradar.cfar.config import CFARConfig
    from denserradar.gt.config import GTConfig
    from denserradar.metrics.config import EvalConfig
    from denserradar.models.config import ModelConfig
    from denserradar.synth.config import SynthConfig
    from denserradar.train.config import TrainConfig

    return {"synth": SynthConfig, "gt": GTConfig, "cfar": CFARConfig, "model": ModelConfig,
            "train": TrainConfig, "eval": EvalConfig}


def build_config_model() -> type[BaseModel]:
    """The composed project config (built lazily so importing this module stays light)."""
    from pydantic import Field, create_model

    fields = {name: (cls, Field(default_factory=cls)) for name, cls in _sections().items()}
    return create_model("Config", __base__=StrictModel, **fields)


def load_project_config(path: str | Path | None = None, overrides: dict | None = None) -> BaseModel:
    return load_config(build_config_model(), path, overrides)
