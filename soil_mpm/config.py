"""Typed soil configuration (read from ``configs/soil.yaml`` with :func:`load_soil_config`).

All values SI. The YAML holds shared sections plus resolution presets (``train``,
``fidelity``) that override the ``resolution`` section.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

from lhd_common.config import ConfigError, check_finite, config_path, load_config, require

from omegaconf import OmegaConf


@dataclass
class MaterialConfig:
    """Mohr–Coulomb elastoplastic muck.

    E, nu: elastic constants of the *bulk* muck (not intact rock). Blasted, loose rock behaves
    like a coarse gravel with a tangent modulus of tens of MPa; we use 3 MPa by default, a
    named shortcut (see docs/soil_mpm.md): explicit MPM's substep scales with 1/sqrt(E), and
    at 3 MPa the confined self-weight strain at the bottom of a 3 m pile is rho*g*h/M ~ 2 %.
    """
    model: str = "mohr_coulomb"          # "mohr_coulomb" (principal-stress return) | "drucker_prager"
    youngs_modulus: float = 3.0e6        # Pa [modelling shortcut: soft, see docstring]
    poisson_ratio: float = 0.3           # - (K0 = nu/(1-nu) = 0.43 at rest)
    friction_angle_deg: float = 50.0     # deg [paper]
    cohesion: float = 6.0e3              # Pa [paper]
    dilatancy_angle_deg: float = 0.0     # deg, plastic potential angle (non-associated when < phi)
    tension_cutoff: float = -1.0         # Pa, max principal tension; < 0 means "at the MC apex c/tan(phi)"
    # a particle dilated beyond this volume ratio J is loose rock without a contact network:
    # its stress is zeroed and J held there [modelling shortcut: docs/soil_mpm.md, blow-ups]
    loose_volume_ratio: float = 3.0
    # the elastic moduli of a dilated particle (J > 1) are divided by J (a Kirchhoff-rate law: the stiffness follows
    # the density), so its wave speed stays the settled pile's, the one the CFL substep is chosen from; without it
    # a particle at J carries sqrt(J) times that speed (a CFL number of 0.7 is unstable past J = 2.04: the blow-up
    # of 23 Dec) [modelling shortcut: docs/soil_mpm.md, "Loose rock is softer"]
    loose_softening: bool = True
    density: float = 2700.0              # kg/m^3 mean [paper]
    density_spread: float = 200.0        # kg/m^3 half-width of the uniform per-pile perturbation [paper]

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.model in ("mohr_coulomb", "drucker_prager"),
                f"material 'model' must be 'mohr_coulomb' or 'drucker_prager', got '{self.model}'")
        require(self.youngs_modulus > 0, f"material 'youngs_modulus' must be > 0, got {self.youngs_modulus}")
        require(-1.0 < self.poisson_ratio < 0.5, f"material 'poisson_ratio' must be in (-1, 0.5), got {self.poisson_ratio}")
        require(0.0 < self.friction_angle_deg < 89.0, f"material 'friction_angle_deg' must be in (0, 89), got {self.friction_angle_deg}")
        require(self.cohesion >= 0, f"material 'cohesion' must be >= 0, got {self.cohesion}")
        require(isinstance(self.loose_softening, bool),
                f"material 'loose_softening' must be true or false, got {self.loose_softening!r}")
        require(self.loose_volume_ratio > 1.0, f"material 'loose_volume_ratio' must be > 1, got {self.loose_volume_ratio}")
        require(0.0 <= self.dilatancy_angle_deg <= self.friction_angle_deg,
                f"material 'dilatancy_angle_deg' must be in [0, friction_angle_deg], got {self.dilatancy_angle_deg}")
        require(self.density > 0, f"material 'density' must be > 0, got {self.density}")
        require(0 <= self.density_spread < self.density, f"material 'density_spread' must be in [0, density), got {self.density_spread}")

    @property
    def shear_modulus(self) -> float:
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def lame_lambda(self) -> float:
        E, nu = self.youngs_modulus, self.poisson_ratio
        return E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))

    @property
    def p_wave_speed(self) -> float:
        """sqrt((K + 4G/3)/rho) at the highest density of the spread, m/s."""
        m = self.lame_lambda + 2.0 * self.shear_modulus
        return math.sqrt(m / (self.density - self.density_spread))

    @property
    def apex(self) -> float:
        """Hydrostatic tension of the Mohr–Coulomb apex, c / tan(phi), Pa."""
        return self.cohesion / math.tan(math.radians(self.friction_angle_deg))


@dataclass
class ResolutionConfig:
    dx: float = 0.32                     # m, grid spacing (paper's AGX terrain grid: 0.32 m)
    ppc: list[int] = field(default_factory=lambda: [2, 2, 2])  # particles per cell per axis (x, y, z)
    # "full": the ppc lattice; "checkerboard": every other point of it (i+j+k even), half the
    # particles with the same per-axis coverage (2x2x2 -> 4 per cell, tetrahedral pattern)
    lattice: str = "full"
    cfl: float = 0.5                     # dt = cfl * dx / (c_p + |v|max)
    max_dt: float = 1e-2                 # s, upper bound on the substep
    # P2G partitions: the active list is split into this many contiguous chunks, each scattered
    # serially into a private grid copy, summed in a fixed order in the grid pass (deterministic,
    # no float atomics, work for this many threads however small the zone). A fixed setting,
    # not the thread count, so a run gives the same bits on 1 or 2 threads.
    p2g_partitions: int = 2
    # "carry": every substep is the CFL step and the soil's clock runs within half a substep of
    # the caller's (a step of T takes round((T - lead) / dt) substeps), so no step loses time to
    # rounding its substep count up; "uniform": ceil(T / dt) equal substeps, soil clock exact.
    substep_schedule: str = "carry"

    @property
    def particles_per_cell(self) -> float:
        n = self.ppc[0] * self.ppc[1] * self.ppc[2]
        return n / 2.0 if self.lattice == "checkerboard" else float(n)

    def __post_init__(self) -> None:
        check_finite(self)
        require(0.02 <= self.dx <= 1.0, f"resolution 'dx' must be in [0.02, 1.0] m, got {self.dx}")
        require(len(self.ppc) == 3 and all(1 <= int(n) <= 4 for n in self.ppc),
                f"resolution 'ppc' needs 3 integers in [1, 4], got {self.ppc}")
        require(self.lattice in ("full", "checkerboard"), f"resolution 'lattice' must be 'full' or 'checkerboard', got '{self.lattice}'")
        require(0 < self.cfl <= 0.9, f"resolution 'cfl' must be in (0, 0.9], got {self.cfl}")
        require(self.max_dt > 0, f"resolution 'max_dt' must be > 0, got {self.max_dt}")
        require(self.substep_schedule in ("carry", "uniform"),
                f"resolution 'substep_schedule' must be 'carry' or 'uniform', got '{self.substep_schedule}'")
        require(1 <= self.p2g_partitions <= 8, f"resolution 'p2g_partitions' must be in [1, 8], got {self.p2g_partitions}")


@dataclass
class ToolConfig:
    friction: float = 0.5                # Coulomb coefficient soil on steel [approx]
    margin_cells: float = 0.5            # contact shell thickness around the tool parts, in cells
    penetration_force_scaling: float = 1.0  # neutral = 1; paper samples 5..8 per pile (see docs)
    edge_band_cells: float = 1.0         # radius of the cutting-edge band, in cells
    max_parts: int = 16

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.friction >= 0, f"tool 'friction' must be >= 0, got {self.friction}")
        require(0 <= self.margin_cells <= 2, f"tool 'margin_cells' must be in [0, 2], got {self.margin_cells}")
        require(self.penetration_force_scaling >= 1.0,
                f"tool 'penetration_force_scaling' must be >= 1 (1 = neutral), got {self.penetration_force_scaling}")
        require(self.edge_band_cells > 0, f"tool 'edge_band_cells' must be > 0, got {self.edge_band_cells}")
        require(1 <= self.max_parts <= 64, f"tool 'max_parts' must be in [1, 64], got {self.max_parts}")


@dataclass
class SleepConfig:
    """The active zone (soil_mpm/zone.py): particles at rest outside the zone merge into the
    static terrain ("sleep"); terrain inside the zone, or next to grid nodes that lost their
    balance, is activated again. ``enabled: false`` simulates every particle (no terrain)."""
    enabled: bool = True
    zone_margin: float = 0.64            # m: the zone is the tool's bounding box grown by this on every side
    v_sleep: float = 0.05                # m/s: an active particle outside the zone slower than this ...
    t_sleep: float = 0.1                 # s: ... for this long merges into the terrain
    v_wake: float = 0.2                  # m/s: terrain wakes when a grid node next to it moves faster (0.05 until
                                         # 24 Dec: the soft pile's elastic creep woke half the front; docs, waking)
    a_wake: float = 2.0                  # m/s^2: ... or when a static node's unbalanced acceleration exceeds this
    check_every: int = 8                 # substeps between merge/activation passes (31 ms at dt 3.9 ms)

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.v_sleep > 0 and self.v_wake > 0 and self.a_wake > 0 and self.t_sleep > 0,
                "sleep thresholds must be > 0")
        require(self.check_every >= 1, "sleep 'check_every' must be >= 1")
        require(self.zone_margin > 0, f"sleep 'zone_margin' must be > 0 m, got {self.zone_margin}")


@dataclass
class DomainConfig:
    x_min: float = 15.0                  # m, open end of the soil domain along the drift (face at drift.length)
    max_particles: int = 0               # per environment; 0 = sized from the first pile loaded (x1.25)
    gravity: float = 9.81                # m/s^2
    escape_tolerance_cells: float = 1.0  # a particle this far outside the drift walls is an error

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.max_particles >= 0, "domain 'max_particles' must be >= 0")
        require(self.gravity >= 0, "domain 'gravity' must be >= 0")
        require(self.escape_tolerance_cells > 0, "domain 'escape_tolerance_cells' must be > 0")


@dataclass
class PileConfig:
    shape: str = "convex"                # convex | concave | left_skewed | right_skewed
    mass: float = 350e3                  # kg, total muck (>= 20 loadings of ~13 t) [our choice]
    face_slope_deg: float = 38.0         # deg, initial slope of the pile front (it settles)
    lateral_relief: float = 0.35         # fraction: crest height difference across the drift
    settle_time: float = 3.0             # s of damped settling
    settle_damping: float = 4.0          # 1/s grid velocity damping while settling only
    rest_time: float = 1.0               # s undamped after the damped phase
    seed: int = 0

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.shape in ("convex", "concave", "left_skewed", "right_skewed"),
                f"pile 'shape' must be convex, concave, left_skewed or right_skewed, got '{self.shape}'")
        require(self.mass > 0, f"pile 'mass' must be > 0, got {self.mass}")
        require(5.0 <= self.face_slope_deg <= 80.0, f"pile 'face_slope_deg' must be in [5, 80], got {self.face_slope_deg}")
        require(0 <= self.lateral_relief < 0.9, f"pile 'lateral_relief' must be in [0, 0.9), got {self.lateral_relief}")
        require(self.settle_time >= 0 and self.rest_time >= 0 and self.settle_damping >= 0, "pile settle times must be >= 0")


@dataclass
class SoilConfig:
    preset: str = "train"
    resolution: ResolutionConfig = field(default_factory=ResolutionConfig)
    material: MaterialConfig = field(default_factory=MaterialConfig)
    tool: ToolConfig = field(default_factory=ToolConfig)
    sleep: SleepConfig = field(default_factory=SleepConfig)
    domain: DomainConfig = field(default_factory=DomainConfig)
    pile: PileConfig = field(default_factory=PileConfig)


def load_soil_config(source: str | Mapping[str, Any] | None = "soil.yaml", preset: str | None = None,
                     overrides: Mapping[str, Any] | None = None) -> SoilConfig:
    """Read the soil config; ``preset`` (default: the file's ``preset`` key) selects one of
    ``presets:`` whose entries override the ``resolution`` (and any other) section.

    ``overrides`` is a nested mapping applied last, e.g. ``{"material": {"cohesion": 0.0}}``.
    """
    if source is None:
        data: dict = {}
    elif isinstance(source, Mapping):
        data = dict(source)
    else:
        path = config_path(source)
        data = OmegaConf.to_container(OmegaConf.load(path), resolve=True) or {}
    presets = data.pop("presets", {}) or {}
    name = preset or data.get("preset", "train")
    if presets:
        if name not in presets:
            raise ConfigError(f"soil config: unknown preset '{name}' (have {sorted(presets)})")
        base = OmegaConf.create(data)
        data = OmegaConf.to_container(OmegaConf.merge(base, OmegaConf.create(presets[name])))
    data["preset"] = name
    return load_config(SoilConfig, data, overrides)
