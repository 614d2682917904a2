"""Small shared pieces every package may use: typed YAML configs and the drift geometry.

It knows no soil, vehicle or learning: it is the one source of truth that `soil_mpm`,
`vehicle` and `lhd_taichi` read so that they agree on units and geometry.
"""
from .config import ConfigError, CONFIG_DIR, load_config, config_path
from .drift import DriftGeometry, load_drift

__all__ = ["ConfigError", "CONFIG_DIR", "load_config", "config_path", "DriftGeometry", "load_drift"]
