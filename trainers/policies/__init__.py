"""Policy registry. A member is a ``PolicySpec`` (config dataclass + model class) registered
from its own folder (``chunk_vla/`` is the first); ``build_policy`` makes one from a plain dict,
which is what checkpoints store, so a run can be rebuilt without pickled classes."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import torch.nn as nn

from s2r.config import from_dict, to_dict
from s2r.registry import Registry


@dataclass(frozen=True)
class PolicySpec:
    name: str
    config_cls: type
    model_cls: type


POLICIES: Registry[PolicySpec] = Registry("policy", populate="s2r.trainers.policies.all")


def make_config(name: str, data: dict[str, Any] | None = None) -> Any:
    """The policy's config dataclass from a (partial) mapping; unknown keys are S2RErrors."""
    spec = POLICIES.get(name)
    return from_dict(spec.config_cls, dict(data or {}), where=f"policy.{name}")


def build_policy(name: str, config: Any) -> nn.Module:
    """Build policy ``name`` from its config dataclass or a plain dict."""
    spec = POLICIES.get(name)
    if not dataclasses.is_dataclass(config):
        config = make_config(name, config)
    return spec.model_cls(config)


def policy_config_dict(policy: nn.Module) -> dict[str, Any]:
    return to_dict(policy.config)


__all__ = ["POLICIES", "PolicySpec", "build_policy", "make_config", "policy_config_dict"]
