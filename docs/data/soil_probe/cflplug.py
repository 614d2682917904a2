"""pytest plugin: run the soil validation tests with another CFL number (LHD_PROBE_CFL) and, if LHD_PROBE_PRESET
is set, every scenario on that preset's lattice (as docs/data/preset_fast/fastplug.py). Usage:
    LHD_PROBE_CFL=0.7 LHD_PROBE_PRESET=train_fast PYTHONPATH=docs/data/soil_probe \
        pytest -p cflplug tests/soil/test_validation.py tests/soil/test_validation_blades*.py"""
import functools
import os

from soil_mpm import scenarios

CFL = float(os.environ.get("LHD_PROBE_CFL", "0.5"))
PRESET = os.environ.get("LHD_PROBE_PRESET")
_load = scenarios.load_soil_config


def _with_cfl(source="soil.yaml", preset=None, overrides=None):
    over = dict(overrides or {})
    over["resolution"] = {**over.get("resolution", {}), "cfl": CFL}
    return _load(source, preset=preset, overrides=over)


scenarios.load_soil_config = _with_cfl
if PRESET:
    for n in ("hydrostatic", "column_collapse", "repose", "blade_cutting"):
        setattr(scenarios, n, functools.partial(getattr(scenarios, n), preset=PRESET))
