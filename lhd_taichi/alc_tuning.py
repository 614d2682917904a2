"""`lhd tune-alc`: tune the admittance controller in simulation on the paper's metrics.

Local random search (seeded, so reproducible): candidate 0 is the base config; every further
candidate perturbs the best one so far (log-normal, sigma `--sigma`, each knob of SPACE kept in
its bounds) — a (1+1) evolution strategy. Each candidate runs `--loadings` consecutive loadings on each of `--piles` initial piles
(the same piles and seeds for every candidate) and is scored by

    score = mean productivity [t/s]  (a failed loading counts with its mass, which is what a
            mine would haul, and its full 48 s)  -  failure_penalty * failure rate
            -  energy_weight * mean energy [MJ]

The best candidate is written as a YAML config (default `configs/alc_tuned.yaml`) whose header
records the command, the score and the metrics, so the result can be reproduced and checked.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict

import numpy as np

#: searched parameters: (name, low, high, log-uniform)
SPACE = (
    ("f_ref", 5.0e4, 3.0e5, True),
    ("b", 1.0e5, 6.0e5, True),
    ("k_exit", 0.02, 0.2, True),
    ("k_curl", 0.2, 1.5, True),
    ("curl_bias", 0.05, 0.4, False),
    ("dig_throttle", 0.4, 1.0, False),
    ("exit_lift", 0.35, 0.8, False),
    ("approach_lift", 0.005, 0.1, False),
    ("slip_throttle_factor", 0.1, 0.6, False),
)


def sample(rng: np.random.Generator, base: dict, sigma: float = 0.3) -> dict:
    """Perturb every knob of SPACE multiplicatively (log-normal), clipped to its bounds."""
    out = dict(base)
    for name, lo, hi, _log in SPACE:
        v = max(float(base[name]), 1e-3 * hi)
        out[name] = float(np.clip(v * np.exp(sigma * rng.standard_normal()), lo, hi))
    return out


def score(summary: dict, failure_penalty: float, energy_weight: float) -> float:
    return (summary["productivity_t_per_s"][0] - failure_penalty * summary["failure_rate"]
            - energy_weight * summary["energy_MJ"][0])


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="lhd tune-alc", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="env", help="env config (default configs/env.yaml)")
    p.add_argument("--base", default="alc", help="ALC config to start from (candidate 0 is the base itself)")
    p.add_argument("--candidates", type=int, default=12)
    p.add_argument("--piles", type=int, default=2, help="initial piles per candidate (shapes in order)")
    p.add_argument("--loadings", type=int, default=2, help="consecutive loadings per pile")
    p.add_argument("--failure-penalty", type=float, default=0.5, help="t/s per unit failure rate")
    p.add_argument("--energy-weight", type=float, default=0.0, help="t/s per MJ")
    p.add_argument("--sigma", type=float, default=0.3, help="log-normal perturbation of the best candidate")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="configs/alc_tuned.yaml")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="env config overrides")
    a = p.parse_args(argv)
    from lhd_common.config import load_config

    from .alc import ALCConfig, load_alc_config
    from .bench import _overrides, run_alc_loadings, summarize
    from .config import PILE_SHAPES, load_env_config
    from .envs import MuckingEnv

    ov = _overrides(a.set)
    ov.setdefault("pile", {})["loadings_per_pile"] = max(a.loadings, 1)
    cfg = load_env_config(a.config, ov)
    base = asdict(load_alc_config(a.base))
    rng = np.random.default_rng(a.seed)
    env = MuckingEnv(cfg, seed=a.seed)
    piles = [PILE_SHAPES[i % 4] for i in range(a.piles)]
    results = []
    t0 = time.perf_counter()
    best_params, best_score = base, -np.inf
    for c in range(a.candidates):
        params = base if c == 0 else sample(rng, best_params, a.sigma)
        acfg = load_config(ALCConfig, params)
        recs = run_alc_loadings(cfg, acfg, piles=piles, loadings=a.loadings, seed=a.seed, env=env, progress=False)
        s = summarize(recs)
        sc = score(s, a.failure_penalty, a.energy_weight)
        results.append((sc, params, s))
        if sc > best_score:
            best_score, best_params = sc, params
        print(json.dumps({"candidate": c, "score": round(sc, 4), **{k: s[k] for k in
              ("mass_t", "productivity_t_per_s", "energy_MJ", "failure_rate")}}), file=sys.stderr, flush=True)
    env.close()
    best = max(results, key=lambda r: r[0])
    sc, params, s = best
    cmd = "lhd tune-alc " + " ".join(argv)
    header = [
        "# Admittance controller tuned in simulation by `lhd tune-alc` (lhd_taichi/alc_tuning.py).",
        f"# command: {cmd.strip()}",
        f"# candidates: {a.candidates}, piles x loadings per candidate: {a.piles} x {a.loadings}, seed {a.seed}",
        f"# best score {sc:.4f} (productivity - {a.failure_penalty} x failure rate - {a.energy_weight} x energy MJ)",
        f"# metrics: {json.dumps({k: s[k] for k in ('mass_t', 'productivity_t_per_s', 'energy_MJ', 'failure_rate', 'duration_s')})}",
        f"# wall time {time.perf_counter() - t0:.0f} s",
    ]
    import yaml
    with open(a.out, "w") as f:
        f.write("\n".join(header) + "\n")
        yaml.safe_dump({k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in params.items()}, f,
                       sort_keys=False)
    print(json.dumps({"tune": "alc", "out": a.out, "score": round(sc, 4), **s}), flush=True)
    return 0
