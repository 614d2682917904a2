"""vehicle: the Epiroc ScoopTram ST18 as a PyBullet multibody (see docs/vehicle.md).

    from vehicle import Loader, load_vehicle_config
"""
from .config import VehicleConfig, load_vehicle_config

__all__ = ["Loader", "VehicleConfig", "load_vehicle_config"]


def __getattr__(name):  # lazy: `import vehicle` does not import pybullet
    if name == "Loader":
        from .loader import Loader
        return Loader
    raise AttributeError(name)
