"""The model layer: config loading and validation, the Pinocchio arm, cylinders and flows."""

from hydroarm_control.model.arm import ArmModel, Kinematics, as_vector
from hydroarm_control.model.config import (
    LPM,
    MPA,
    HydroarmConfig,
    Section,
    config_dir,
    default_config_path,
    load_config,
    read_yaml,
)
from hydroarm_control.model.cylinders import CylinderGeometry
from hydroarm_control.model.errors import ConfigError, HydroarmError, InputError

__all__ = [
    "LPM", "MPA", "ArmModel", "ConfigError", "CylinderGeometry", "HydroarmConfig", "HydroarmError",
    "InputError", "Kinematics", "Section", "as_vector", "config_dir", "default_config_path",
    "load_config", "read_yaml",
]
