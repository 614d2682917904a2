"""Soil phase with the heightfield caster against Open3D's scene, alternated in one process (one env, 2 threads)."""
from lhd_taichi.config import load_env_config
from lhd_taichi.envs import MuckingEnv
from lhd_taichi.bench import _run_env, _phases
env = MuckingEnv(load_env_config("env"), seed=0)
env.reset_pile(pile_shape="convex", seed=0)
for k in range(3):
    for hf in (False, True):
        env.core.heightfield_scene = hf
        wall, n = _run_env(env, 64, 192, False, 0, prof=env.world.prof)
        ph = _phases(env.world.prof, n, wall)
        print("heightfield" if hf else "open3d     ", {q: round(ph[q], 2) for q in ("soil", "pybullet", "surface", "cameras", "lidar", "total")})
