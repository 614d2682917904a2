# Admittance controller tuned in simulation by `lhd tune-alc` (lhd_taichi/alc_tuning.py, CMA-ES from `cma`).
# command: lhd tune-alc --workers 1 --generations 10 --popsize 8 --piles 2 --loadings 2 --seed 0 --state runs/tune_alc/state.pkl --out runs/tune_alc/alc_tuned.yaml
# generations 4, population 8, 2 piles x 2 loadings per candidate, seed 0, objective mass, failure penalty 5.0
# incumbent: from generation 3 (-1: the base config), score 9.5877 (mean of 1 evaluations on shared piles)
# its loadings in tuning: {"loadings": 4, "mass_t": 9.588, "mass_std_t": 2.481, "productivity_t_per_s": 0.704, "energy_MJ": 1.667, "failure_rate": 0.0, "errors": 0}
# wall time 8768 s. Training seeds only: compare on unseen evaluation seeds before use.
f_ref: 275639.52032935416
b: 237276.27135671582
k_exit: 0.07679552603887443
k_curl: 1.1600514906978998
curl_bias: 0.28650028143659106
dig_throttle: 0.7216861668922141
approach_throttle: 0.6
slip_max: 0.25
slip_throttle_factor: 0.29675697236808174
f_entry: 30000.0
v_entry: 1.5
exit_lift: 0.4944736993088712
exit_tilt: 0.95
dig_time_max: 15.728005228386568
payload_target: 17500.0
approach_lift: 0.005000080839795837
k_hold: 4.0
k_lat: 0.35
k_heading: 2.0
k_steer: 3.0
max_articulation: 0.35
filter_hz: 3.0
control_dt: 0.0625
