# The coupled loading world and the Mucking / MuckingPosition environments (lhd_taichi.config.EnvConfig).
# SI units. See docs/lhd_taichi.md.
preset: train_fast         # soil_mpm resolution preset: the 0.32 m grid, 4 particles per cell; against `train`'s 8:
                           # loadings 1.6x cheaper, +5 % mass at the same targets (docs/soil_mpm.md, train_fast)
control_dt: 0.0625         # s, 16 Hz [paper]
physics_dt: 0.0078125      # s, 8 PyBullet + soil steps per control step (paper: 0.02 s); 1/64 s lets the
                           # explicit coupling pump the held bucket's 8 Hz mode (docs/lhd_taichi.md §1)
max_duration: 48.0         # s, no end state by then = failed loading [paper]
capacity: 17500.0          # kg, l = mass / capacity [paper]
frame_stack: 4             # [paper]
evaluation: false          # true: density at the upper limit 2900 kg/m^3 [paper]
target_y_range: 2.5        # m, |target y| <= 2.5 (4.5 m half drift - 1.75 m half bucket - 0.25 m)
start_x: 10.0              # m, the loader's start position (waist) on the centre line
depth_dtype: float32
reward:
  w1: 100.0                # [paper]
  w2: 1.0e-6               # J^-1 [paper]
  energy_penalty: true     # false = the paper's controller C
pile:
  density: 2700.0
  density_perturbation: 200.0
  eval_density: 2900.0
  penetration_scaling: [5.0, 8.0]
  loadings_per_pile: 10
  generation_every: 10
  max_generation: 0
ma_camera: {width: 64, height: 36, hfov_deg: 90.0, position: [1.2, 0.0, 3.0], pitch_deg: 20.0, max_range: 20.0}
mpa_camera: {width: 84, height: 44, hfov_deg: 70.0, position: [16.0, 0.0, 4.0], pitch_deg: 18.0, max_range: 20.0}
lidar: {angles_deg: [-60.0, -30.0, 0.0, 30.0, 60.0], position: [1.2, 0.0, 2.9], max_range: 40.0}
# soil_mpm config overrides (configs/soil.yaml); the settled initial piles are cached in .cache/piles/
soil_overrides:
  pile: {settle_time: 1.5, rest_time: 0.5}
