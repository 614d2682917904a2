# Epiroc ScoopTram ST18 for lhd-taichi (vehicle package). Schema and per-field sources:
# vehicle/config.py. [paper] Backman et al. 2021; [approx] data-sheet class figures (+-10 %,
# ../shared/reference/scenario.md); [ours] modelling choices. SI units; vehicle frame x forward,
# y left, z up, origin on the ground under the waist joint. Values equal to the defaults are
# repeated here so that this file is the readable parameter sheet.
dt: 0.015625                 # s, 16 Hz control x 4 physics steps [ours; paper 0.02]
solver_iterations: 30          # velocity motors track within ~2 % under heavy load; 20 -> ~10 %
gravity: 9.81
start_pose: [10.0, 0.0, 0.0] # x, y of the waist, yaw [rad]; the muck pile starts at x = 21
start_noise: [0.0, 0.0, 0.0] # uniform +- noise on start_pose when reset(seed=...)
start_boom_deg: 6.0          # boom angle at reset (0 = lowest) [ours]
start_bucket_deg: 5.0        # bucket angle at reset rel. boom (+ = curl) [ours]

mass:
  total: 50000.0             # [paper] 50 t
  front_frame: 9000.0        # [ours]
  boom: 4200.0               # [ours]
  bucket: 6000.0             # [approx]
  wheel: 1100.0              # [approx] 29.5R29 tyre + rim, each
  rear_axle: 2600.0          # [ours]
  front_axle_load_fraction: 0.42   # [approx] empty machine; sets the rear frame CoM

chassis:
  wheelbase: 4.0             # [approx]
  track: 2.25                # [approx] 3.0 m width over tyres
  wheel_radius: 0.95         # [approx] 1.9 m tyre
  wheel_width: 0.75          # [approx]
  waist_height: 1.0          # [ours]
  rear_length: 5.15          # [approx] 11.3 m overall length with the bucket
  frame_half_width: 1.35
  boom_pivot: [1.0, 2.3]     # (x, z) [ours]
  bucket_pivot: [4.0, 0.70]  # (x, z) boom lowest [ours]
  boom_width: 2.4
  articulation_limit_deg: 42.5   # [approx]
  rear_axle_oscillation_deg: 8.0 # [approx]
  boom_range_deg: 60.0       # [ours]
  bucket_range_deg: [-40.0, 45.0]  # [ours] dump .. curl, relative to the boom

bucket:
  width: 3.5                 # [paper]
  back_x: 0.15
  floor_z: -0.55
  top_z: 1.25
  lip_x: 2.25
  side_top_front: [1.40, 0.85]   # inner volume ~8.8 m^3 [approx 8.6 m^3]
  plate: 0.06
  link_pin: [0.05, 0.85]

hydraulics:
  relief_pressure: 25.0e6    # Pa [approx]
  force_scale_rpm: [0.0, 800.0, 1400.0, 2400.0]
  force_scale: [0.0, 0.55, 1.0, 1.0]     # [ours] "max force limited by engine speed" [paper]
  flow_scale_rpm: [0.0, 2100.0, 2400.0]
  flow_scale: [0.0, 1.0, 1.0]            # [ours] pump flow ~ engine speed
  lift: {count: 2, bore: 0.215, v_extend: 0.116, v_retract: 0.195}   # raise ~7.5 s, lower ~4.5 s [approx]
  tilt: {count: 1, bore: 0.24, v_extend: 0.38, v_retract: 0.46}      # dump ~2.5 s [approx]
  steer: {count: 2, bore: 0.13, v_extend: 0.20, v_retract: 0.20}     # [ours]
  lift_frame_pin: [-0.3, -1.3]
  lift_boom_pin: [1.8, -0.6]
  tilt_frame_pin: [0.3, 0.15]
  zbar_crank_pivot: [2.35, -0.45]
  zbar_crank_lower: 0.75
  zbar_crank_upper: 0.75
  zbar_lower_dir: [0.25, -1.0]
  steer_rear_pin: [-0.9, 0.55]
  steer_front_pin: [0.9, 0.55]

engine:                      # [approx] ~300 kW at 2100 rpm, ~2000 N m at 1400 rpm
  torque_rpm: [600.0, 800.0, 1000.0, 1200.0, 1400.0, 1600.0, 1800.0, 2000.0, 2100.0, 2300.0]
  torque: [700.0, 1100.0, 1450.0, 1800.0, 2000.0, 1950.0, 1800.0, 1500.0, 1365.0, 0.0]
  idle_rpm: 800.0
  max_rpm: 2300.0
  rated_rpm: 2100.0
  inertia: 3.5
  friction: 60.0
  friction_per_rad_s: 0.25
  idle_gain: 0.05

converter:
  stall_rpm: 1900.0          # [approx]
  speed_ratio: [0.0, 0.4, 0.6, 0.8, 0.9, 0.95, 1.0]
  torque_ratio: [2.6, 1.96, 1.64, 1.1, 1.0, 1.0, 1.0]
  capacity: [1.0, 1.0, 0.95, 0.8, 0.55, 0.3, 0.0]

drivetrain:
  gears: [6.23, 3.47, 1.98, 1.165]          # [ours] fitted to top_speed_kmh (measured, flat floor)
  reverse_gears: [6.23, 3.47, 1.98, 1.165]
  axle_ratio: 26.0
  efficiency: 0.90
  rolling_resistance: 0.02
  top_speed_kmh: [5.0, 8.9, 15.1, 24.0]    # [approx] data-sheet class
  wheel_damping: 50.0

tyre:
  stiffness: 2.0e6           # N/m [approx]
  damping: 5.0e4             # N s/m [ours]
  friction: 1.0

sensors:
  lidar_angles_deg: [-60.0, -30.0, 0.0, 30.0, 60.0]
  lidar_origin: [1.2, 0.0, 2.9]
  lidar_range: 40.0
  slip_threshold: 0.3
  slip_min_speed: 0.3
