# Admittance controller tuned in simulation by `lhd tune-alc` (lhd_taichi/alc_tuning.py, CMA-ES from `cma`).
# command: lhd tune-alc --base configs/alc_tuned.yaml --workers 2 --generations 4 --popsize 8 --piles 2 --loadings 2 --seed 0 --state runs/tune_alc_m045/state.pkl --out runs/tune_alc_m045/alc_tuned_m045.yaml --set soil_overrides.tool.margin_cells=0.45
# generations 4, population 8, 2 piles x 2 loadings per candidate, seed 0, objective mass, failure penalty 5.0
# incumbent: from generation 1 (-1: the base config), score 10.5154 (mean of 3 evaluations on shared piles)
# its loadings in tuning: {"loadings": 12, "mass_t": 10.515, "mass_std_t": 1.269, "productivity_t_per_s": 0.737, "energy_MJ": 1.576, "failure_rate": 0.0, "errors": 0}
# wall time 307 s. Training seeds only: compare on unseen evaluation seeds before use.
f_ref: 294992.2013661617
b: 154166.9040202294
k_exit: 0.04388237496516064
k_curl: 0.6607353408636949
curl_bias: 0.3091313585983011
dig_throttle: 0.6447146780581524
approach_throttle: 0.6
slip_max: 0.25
slip_throttle_factor: 0.3646257027706056
f_entry: 30000.0
v_entry: 1.5
exit_lift: 0.6148988636449617
exit_tilt: 0.95
dig_time_max: 17.678870218631314
payload_target: 17500.0
approach_lift: 0.005621853055926785
k_hold: 4.0
k_lat: 0.35
k_heading: 2.0
k_steer: 3.0
max_articulation: 0.35
filter_hz: 3.0
control_dt: 0.0625
