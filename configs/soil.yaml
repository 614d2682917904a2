# Soil (muck pile) model: soil_mpm. SI units. See docs/soil_mpm.md for the formulation.
preset: train
material:
  model: mohr_coulomb        # or drucker_prager (cone fitted to MC, compression meridian)
  youngs_modulus: 3.0e6      # Pa  [modelling shortcut: soft bulk muck; softer fails the hydrostatic check, see docs]
  poisson_ratio: 0.3
  friction_angle_deg: 50.0   # [paper]
  cohesion: 6000.0           # Pa [paper]
  dilatancy_angle_deg: 0.0
  tension_cutoff: -1.0       # Pa; < 0 = at the Mohr-Coulomb apex c/tan(phi)
  density: 2700.0            # kg/m^3 [paper]
  density_spread: 200.0      # +- kg/m^3 per pile [paper]
tool:
  friction: 0.5
  margin_cells: 0.5
  penetration_force_scaling: 1.0   # neutral; the paper samples 5..8 per pile
  edge_band_cells: 1.0
sleep:                       # the active zone (soil_mpm/zone.py)
  enabled: true
  zone_margin: 0.64          # m around the tool's box (2 cells at 0.32 m; docs: zone margin)
domain:
  x_min: 15.0                # m; the drift face is at drift.length (configs/drift.yaml)
pile:
  shape: convex
  mass: 350000.0             # kg (about 25 loadings of 13 t)
presets:
  # CFL 0.8 on the train grid since 24 Dec (0.7 from 23 Dec, 0.5 before): 1.6x the CFL 0.5 substep; with dilated
  # rock's moduli / J (material.loose_softening) the tuned ALC loads the same at 0.8 as at 0.7 (+0.09 +- 0.10 t,
  # +0.03 MJ on 40 paired loadings) and the validation suite passes; docs/soil_mpm.md, "A longer substep"
  train:                     # about the paper's 0.32 m AGX terrain grid
    resolution: {dx: 0.32, ppc: [2, 2, 2], cfl: 0.8, max_dt: 1.0e-2}
  train_fast:                # train grid with half the particles (4 per cell, tetrahedral pattern)
    resolution: {dx: 0.32, ppc: [2, 2, 2], lattice: checkerboard, cfl: 0.8, max_dt: 1.0e-2}
  fidelity:
    resolution: {dx: 0.10, ppc: [2, 2, 2], cfl: 0.5, max_dt: 4.0e-3}
