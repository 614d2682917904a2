"""Run the soil validation tests with the train_fast preset's lattice (checkerboard, 4 particles per cell)."""
import functools
from soil_mpm import scenarios
for n in ("hydrostatic", "column_collapse", "repose", "blade_cutting"):
    setattr(scenarios, n, functools.partial(getattr(scenarios, n), preset="train_fast"))
