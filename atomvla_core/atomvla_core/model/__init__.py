"""The AtomVLA policy: Qwen3-VL backbone + cross-attention DiT flow-matching action head.

Public names (imported lazily, so `import atomvla_core.model` stays cheap):
  AtomVLAPolicy, PolicyContext                 model.policy
  PolicyConfig, get_policy_config, POLICY_CONFIGS ("tiny", "demo", "qwen3vl-4b")   model.config
  load_policy, save_policy, CheckpointError, PickleRefusedError             model.checkpoint
  EulerSampler, SampleResult, Sampler, VelocityFn                           model.flow
  Normalizer                                                                model.normalization
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "AtomVLAPolicy": "policy",
    "PolicyContext": "policy",
    "PolicyConfig": "config",
    "BackboneConfig": "config",
    "ActionHeadConfig": "config",
    "FlowConfig": "config",
    "get_policy_config": "config",
    "POLICY_CONFIGS": "config",
    "INPUT_MODES": "config",
    "load_policy": "checkpoint",
    "save_policy": "checkpoint",
    "CheckpointError": "checkpoint",
    "PickleRefusedError": "checkpoint",
    "EulerSampler": "flow",
    "SampleResult": "flow",
    "Sampler": "flow",
    "VelocityFn": "flow",
    "Normalizer": "normalization",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
