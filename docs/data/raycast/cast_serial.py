"""The camera's cast on the pool against on the calling thread, alternated in one process (one env, 2 threads)."""
from lhd_taichi.config import load_env_config
from lhd_taichi.envs import MuckingEnv
from lhd_taichi.bench import _run_env, _phases
env = MuckingEnv(load_env_config("env"), seed=0)
env.reset_pile(pile_shape="convex", seed=0)
c = env.core.scene_cache.caster
k_pool, k_serial = c._k, c._k_small
for k in range(3):
    for name, kern in (("pool  ", k_pool), ("serial", k_serial)):
        c._k = kern
        wall, n = _run_env(env, 64, 192, False, 0, prof=env.world.prof)
        ph = _phases(env.world.prof, n, wall)
        print(name, {q: round(ph[q], 2) for q in ("soil", "pybullet", "surface", "cameras", "lidar", "total")})
