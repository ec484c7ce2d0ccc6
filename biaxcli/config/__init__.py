"""Configuration of a biax run: one frozen pydantic model tree read from TOML, and what follows
from it.

The package in its parts:

* :mod:`.schema`: the models (``[specimen]``, ``[particles]``, ...; :class:`Config`), built from
  :mod:`.fields` (constrained numbers, fields with unit and symbol) and :mod:`.stage_list` (the
  stages a config may name);
* :mod:`.messages`: pydantic's errors as one plain message per problem,
  ``<dotted.key> = <value as given>: <what is allowed>``, collected in a :class:`ConfigError`;
* :mod:`.loader`: TOML file or text to a validated Config, and back;
* :mod:`.overrides`: ``section.key=value`` items applied to a Config;
* :mod:`.derived`: the physics derived from a Config (stiffnesses, radii, counts, engine options);
* :mod:`.checks`: the plausibility checks the schema runs (box size, particle count, stiffness,
  gravity);
* :mod:`.resources`: whether a run's particles fit the machine's memory;
* :mod:`.grading`: the grain-size distributions (requested grading, count, sampling by mass);
* :mod:`.files`: the files a config names (the imported packing, a grading curve's CSV).

Public API (all importable from ``biaxcli.config``)::

    load_config(path) -> Config
    config_from_dict(data, source=None) -> Config
    config_from_toml_text(text, source=None) -> Config
    config_to_toml(cfg) -> str
    config_with_overrides(cfg, ["section.key=value", ...]) -> Config
    ball_kn(cfg), ball_ks(cfg), contact_kn(cfg), wall_kn(cfg, which), wall_ks(cfg, which)
    ball_stiffness(cfg), wall_stiffness(cfg), engine_options(cfg, radius)
    r_max(cfg), mean_r2(cfg), estimated_particle_count(cfg), fishtank_particle_count(cfg)
    estimated_memory(cfg), machine_memory(), check_resources(cfg)
"""

from __future__ import annotations

from ..errors import ConfigError
from . import files, grading
from .checks import (FORCE_CHAIN_FACTOR, MAX_OVERLAP_FRACTION, MAX_PARTICLES, MAX_VELOCITY_IMPEDANCE, MAX_VELOCITY_LAG,
                     MIN_PARTICLES, MIN_RMAX_ACROSS, OUTSIDE_FRACTION, specimen_problems, stiffness_problems, velocity_problems)
from .derived import (ball_contact_kn, ball_kn, ball_ks, ball_stiffness, boundary_ball_stiffness, boundary_ball_timestep,
                      column_count, contact_kn, contact_modulus, engine_options, estimated_particle_count, fishtank_count,
                      fishtank_particle_count, inertial_number, load_timestep_factor, mean_diameter, mean_r2,
                      nominal_inertial_number, platen_impedance_ratio, r_max,
                      velocity_servo_lag, wall_kn, wall_ks, wall_stiffness)
from .loader import config_from_dict, config_from_toml_text, config_to_toml, load_config, parse_toml, read_toml
from .overrides import config_with_overrides, parse_value
from .resources import BASE_MEMORY, BYTES_PER_PARTICLE, check_resources, estimated_memory, machine_memory
from .schema import (NEW_RUN_CHECKS, SECTIONS, STORED_DEFAULTS, BoundaryConfig, Config, EngineConfig, GenerateConfig, LoadingConfig,
                     ParticlesConfig, ServoConfig, SpecimenConfig, WallsConfig)
from .stage_list import DEFAULT_STAGES, MODE_STAGES, STAGES, StageName, default_stages

__all__ = [
    "STAGES", "MODE_STAGES", "DEFAULT_STAGES", "StageName", "default_stages",
    "files", "grading", "ConfigError", "Config", "SpecimenConfig", "ParticlesConfig", "WallsConfig", "ServoConfig",
    "LoadingConfig", "BoundaryConfig", "EngineConfig", "GenerateConfig", "SECTIONS", "NEW_RUN_CHECKS", "STORED_DEFAULTS",
    "load_config", "config_from_dict", "config_from_toml_text", "config_to_toml", "config_with_overrides",
    "parse_value", "parse_toml", "read_toml",
    "ball_kn", "ball_ks", "contact_kn", "contact_modulus", "wall_kn", "wall_ks", "ball_stiffness", "wall_stiffness",
    "engine_options", "column_count", "load_timestep_factor", "boundary_ball_stiffness", "inertial_number",
    "boundary_ball_timestep", "ball_contact_kn", "velocity_servo_lag", "mean_diameter",
    "nominal_inertial_number", "platen_impedance_ratio", "r_max", "mean_r2", "estimated_particle_count", "fishtank_particle_count", "fishtank_count",
    "MIN_RMAX_ACROSS", "MAX_OVERLAP_FRACTION", "FORCE_CHAIN_FACTOR", "OUTSIDE_FRACTION", "MAX_PARTICLES",
    "MIN_PARTICLES", "MAX_VELOCITY_LAG", "MAX_VELOCITY_IMPEDANCE", "specimen_problems", "stiffness_problems", "velocity_problems",
    "BYTES_PER_PARTICLE", "BASE_MEMORY", "estimated_memory", "machine_memory", "check_resources",
]
