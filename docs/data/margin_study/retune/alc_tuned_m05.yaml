# Admittance controller tuned in simulation by `lhd tune-alc` (lhd_taichi/alc_tuning.py, CMA-ES from `cma`).
# command: lhd tune-alc --base configs/alc_tuned.yaml --workers 2 --generations 4 --popsize 8 --piles 2 --loadings 2 --seed 0 --state runs/tune_alc_m05/state.pkl --out runs/tune_alc_m05/alc_tuned_m05.yaml
# generations 4, population 8, 2 piles x 2 loadings per candidate, seed 0, objective mass, failure penalty 5.0
# incumbent: from generation 3 (-1: the base config), score 9.4346 (mean of 1 evaluations on shared piles)
# its loadings in tuning: {"loadings": 4, "mass_t": 9.435, "mass_std_t": 1.143, "productivity_t_per_s": 0.809, "energy_MJ": 1.382, "failure_rate": 0.0, "errors": 0}
# wall time 367 s. Training seeds only: compare on unseen evaluation seeds before use.
f_ref: 277554.18717598636
b: 204095.85334337922
k_exit: 0.020034791722010198
k_curl: 1.0126702539810013
curl_bias: 0.37425815617497493
dig_throttle: 0.7815404887045938
approach_throttle: 0.6
slip_max: 0.25
slip_throttle_factor: 0.2964494777378157
f_entry: 30000.0
v_entry: 1.5
exit_lift: 0.6501266245196028
exit_tilt: 0.95
dig_time_max: 14.147978589494297
payload_target: 17500.0
approach_lift: 0.015408959393166652
k_hold: 4.0
k_lat: 0.35
k_heading: 2.0
k_steer: 3.0
max_articulation: 0.35
filter_hz: 3.0
control_dt: 0.0625
