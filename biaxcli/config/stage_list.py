"""The stages a config may name: the pipeline's order, the membrane stages of each boundary mode,
the default ``stages`` of a mode and the check of a ``stages`` list.  Kept as one unit, apart from
the schema, so that the stage list can come from the stages' own declarations in one edit."""

from __future__ import annotations

from typing import Literal

from .messages import show

__all__ = ["STAGES", "MODE_STAGES", "default_stages", "DEFAULT_STAGES", "StageName", "check_stages",
           "stages_of_the_mode"]

#: The pipeline, in the order the stages run.
STAGES: tuple[str, ...] = ("generate", "seat", "membrane-init", "homogenize", "load")
#: the stages run when a config names none: those this version of biax implements
#: the membrane stages each boundary mode runs between seat and load
MODE_STAGES: dict[str, tuple[str, ...]] = {"rigid": (), "stress": ("membrane-init", "homogenize"),
                                           "velocity": ("membrane-init",)}


def default_stages(mode: str) -> tuple[str, ...]:
    """The whole pipeline for a boundary mode: generate, seat, its membrane stages, load."""
    return ("generate", "seat", *MODE_STAGES.get(mode, ()), "load")


#: ``stages`` when the config does not set it (the default boundary mode, "stress")
DEFAULT_STAGES: tuple[str, ...] = default_stages("stress")

StageName = Literal["generate", "seat", "membrane-init", "homogenize", "load"]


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
