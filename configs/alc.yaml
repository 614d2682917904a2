# Admittance controller (lhd_taichi.alc.ALCConfig). Untuned defaults until `lhd tune-alc` writes configs/alc_tuned.yaml.
f_ref: 150000.0
