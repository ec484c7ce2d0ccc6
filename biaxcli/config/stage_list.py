"""The stages a config may name: the pipeline's order, the membrane stages of each boundary mode,
the default ``stages`` of a mode (all from the stages' declarations) and the check of a ``stages``
list."""

from __future__ import annotations

from typing import Literal

from ..stages import registry as _registry
from .messages import show

__all__ = ["STAGES", "MODE_STAGES", "default_stages", "DEFAULT_STAGES", "StageName", "check_stages",
           "stages_of_the_mode"]

#: the pipeline in the order the stages run, the membrane stages each boundary mode runs between
#: seat and load, and each mode's whole pipeline: from the stages' declarations
#: (:mod:`biaxcli.stages.registry`, which imports nothing, so the config stays below the stages)
STAGES: tuple[str, ...] = _registry.NAMES
MODE_STAGES: dict[str, tuple[str, ...]] = _registry.MODE_STAGES
default_stages = _registry.default_stages

#: ``stages`` when the config does not set it (the default boundary mode, "stress")
DEFAULT_STAGES: tuple[str, ...] = default_stages("stress")

StageName = Literal[_registry.NAMES]


def check_stages(v: tuple[str, ...]) -> tuple[str, ...]:
    """The ``stages`` validator: at least one, none twice, in pipeline order."""
    if not v:
        raise ValueError(f"must name at least one stage of {show(list(STAGES))}")
    if len(set(v)) != len(v):
        raise ValueError("must not repeat a stage")
    if list(v) != sorted(v, key=STAGES.index):
        raise ValueError(f"must be in pipeline order {show(list(STAGES))}")
    return v


def stages_of_the_mode(data):
    """A raw config (before validation) with ``stages`` set to its boundary mode's pipeline where
    it names none."""
    if isinstance(data, dict) and "stages" not in data:
        boundary = data.get("boundary")
        mode = boundary.get("mode", "stress") if isinstance(boundary, dict) else "stress"
        data = {**data, "stages": default_stages(mode) if isinstance(mode, str) else DEFAULT_STAGES}
    return data
