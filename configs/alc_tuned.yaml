# Admittance controller tuned in simulation by `lhd tune-alc` (lhd_taichi/alc_tuning.py).
# command: lhd tune-alc --config env --candidates 6 --piles 2 --loadings 1 --seed 0 --out configs/alc_tuned.yaml
# candidates: 6, piles x loadings per candidate: 2 x 1, seed 0
# best score 0.9120 (productivity - 0.5 x failure rate - 0.0 x energy MJ)
# metrics: {"mass_t": [8.473, 3.037], "productivity_t_per_s": [0.912, 0.358], "energy_MJ": [1.93, 0.002], "failure_rate": 0.0, "duration_s": [9.438, 0.375]}
# wall time 279 s
f_ref: 150000.0
b: 300000.0
k_exit: 0.08
k_curl: 0.6
curl_bias: 0.15
dig_throttle: 0.8
approach_throttle: 0.6
slip_max: 0.25
slip_throttle_factor: 0.25
f_entry: 30000.0
v_entry: 1.5
exit_lift: 0.6
exit_tilt: 0.95
dig_time_max: 14.0
payload_target: 17500.0
approach_lift: 0.02
k_hold: 4.0
k_lat: 0.35
k_heading: 2.0
k_steer: 3.0
max_articulation: 0.35
filter_hz: 3.0
control_dt: 0.0625
