"""Where the ALC's edge rule points at thresholds 0.15 / 0.3 / 0.5 m over 8 tuned-ALC loadings of the convex pile
(each loading dug where the 0.15 m rule says), on a given preset."""
import sys, json
import numpy as np
from lhd_taichi.config import load_env_config
from lhd_taichi.alc import ALC, choose_edge_position, load_alc_config
from lhd_taichi.envs import MuckingEnv
preset = sys.argv[1]
cfg = load_env_config("env_eval", {"preset": preset, "pile": {"loadings_per_pile": 1000000}})
env = MuckingEnv(cfg, seed=0)
alc = ALC(load_alc_config("configs/alc_tuned.yaml"), position_mode="edge", target_range=cfg.target_y_range).bind(env)
env.reset_pile(pile_shape="convex", seed=7)
for k in range(8):
    hm = env.heightmap()
    h, x0, y0, dx = hm
    ys = {t: choose_edge_position(h, x0, y0, dx, y_range=cfg.target_y_range, threshold=t) for t in (0.15, 0.3, 0.5)}
    # edge x per lateral column at each threshold, at the columns near y = 0 and at the chosen place
    nx, ny = h.shape
    xs = x0 + dx * np.arange(nx); yc = y0 + dx * np.arange(ny)
    def edge(t):
        above = h > t
        return np.where(above.any(axis=0), xs[np.argmax(above, axis=0)], np.nan)
    j0 = int(np.argmin(np.abs(yc)))
    print(json.dumps({"preset": preset, "loading": k, "y_by_threshold": ys,
                      "edge_x_at_y0": {t: float(edge(t)[j0]) for t in (0.15, 0.3, 0.5)},
                      "h_profile_y0": [round(float(v), 2) for v in h[:, j0] if v > 0][:12]}), flush=True)
    y = ys[0.15]
    obs, _ = env.reset(seed=k, options={"target_y": y})
    alc.reset(y)
    while True:
        obs, r, te, tr, info = env.step(alc.act(obs))
        if te or tr:
            break
    print(json.dumps({"mass_t": round(info["mass"] / 1000, 2), "y": y}), flush=True)
