# Admittance controller (lhd_taichi.alc.ALCConfig): the hand-set starting point of `lhd tune-alc`.
# The tuned result is configs/alc_tuned.yaml (used by lhd demo when present). SI units.
f_ref: 150000.0          # N, target dig force
b: 300000.0              # N per unit lift command
k_exit: 0.08             # 1/s
k_curl: 0.6
curl_bias: 0.15
dig_throttle: 0.8
approach_throttle: 0.6
slip_max: 0.25
slip_throttle_factor: 0.25
f_entry: 30000.0         # N
v_entry: 1.5             # m/s
exit_lift: 0.6
exit_tilt: 0.95
dig_time_max: 14.0       # s
payload_target: 17500.0  # kg
approach_lift: 0.02
