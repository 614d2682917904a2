# A small, quick coupled world for tests (tests/env): a 100 t pile with its toe at x = 26 m
# (about 1.5 m high), the loader starting 3 m before the toe. Same physics as configs/env.yaml.
preset: train_fast
start_x: 16.5
pile:
  toe_x: 26.0
soil_overrides:
  pile: {mass: 100000.0, settle_time: 1.0, rest_time: 0.3}
