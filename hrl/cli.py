"""`lhd train` and `lhd eval` (dispatched from lhd_taichi/cli.py)."""
from __future__ import annotations

import argparse
import json
import sys

from lhd_common.config import ConfigError


def train_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="lhd train", description="Train a controller from a config (resumable).")
    p.add_argument("config", help="train config (path or name in configs/, e.g. train_stage1)")
    p.add_argument("overrides", nargs="*", help="key=value overrides, e.g. total_loadings=100 ma.sac.batch_size=128")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoints/last.pt if it exists")
    p.add_argument("--out", help="output directory (overrides out_dir)")
    p.add_argument("--seed", type=int)
    p.add_argument("--no-progress", action="store_true")
    from hrl.distributed import RayUnavailable, add_ray_arguments, ray_options
    add_ray_arguments(p)
    a = p.parse_intermixed_args(argv)
    from hrl.config import load_train_config, parse_overrides
    try:
        ov = parse_overrides(a.overrides)
        if a.out:
            ov["out_dir"] = a.out
        if a.seed is not None:
            ov["seed"] = a.seed
        if a.no_progress:
            ov["progress"] = False
        cfg = load_train_config(a.config, ov)
    except ConfigError as e:
        print(f"lhd train: {e}", file=sys.stderr)
        return 2
    from pathlib import Path
    last = Path(cfg.out_dir) / "checkpoints" / "last.pt"
    if last.exists() and not a.resume:
        print(f"lhd train: {last} exists; pass --resume to continue it or --out for a new run "
              f"(nothing was overwritten)", file=sys.stderr)
        return 2
    try:
        result = train(cfg, resume=a.resume, ray=ray_options(a))
    except (ValueError, TypeError, KeyError, FileNotFoundError, RayUnavailable) as e:
        print(f"lhd train: {e}", file=sys.stderr)
        return 2
    print(json.dumps({k: v for k, v in result.items() if isinstance(v, (int, float, str))}))
    return 0


def train(cfg, resume: bool = False, ray: dict | None = None) -> dict:
    """One run; `ray` (hrl.distributed: {"address", "workers"}) collects the episodes on Ray rollout workers."""
    if ray is not None and cfg.kind not in ("sac", "options"):
        raise ValueError(f"--ray: kind '{cfg.kind}' does not run on Ray (kinds 'sac' and 'options' do: rollout "
                         f"workers and one learner, docs/ray.md)")
    if cfg.kind == "sac":
        from hrl.trainer import SACTrainer
        if ray is not None:
            from hrl.distributed import connect, train_sac_on_ray
            connect(ray.get("address"))  # first: a bad address fails before the env and networks are built
            return train_sac_on_ray(SACTrainer(cfg), resume, **ray)
        return SACTrainer(cfg).train(resume)
    if cfg.kind == "options":
        from hrl.options import OptionsTrainer
        if ray is not None:
            from hrl.distributed import connect
            connect(ray.get("address"))  # first: a bad address fails before the env and networks are built
        return OptionsTrainer(cfg).train(resume, ray=ray)
    from hrl.ppo import train_ppo
    return train_ppo(cfg, resume)


def eval_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="lhd eval", description="Evaluate a controller with the paper's protocol "
                                "(4 initial piles x 20 consecutive loadings, pile reset after 20, N loadings).")
    p.add_argument("config", nargs="?", help="eval config (default: configs/eval.yaml if present)")
    p.add_argument("--ma", help="loading controller: sac:PATH | ppo:PATH | alc:CONFIG | py:MOD:FN[:ARG]")
    p.add_argument("--positions", help="position controller: mpa:PATH | random | fixed:Y | py:MOD:FN[:ARG]")
    p.add_argument("--loadings", type=int, help="number of loadings (default 953)")
    p.add_argument("--out", help="output directory (resumes if it holds the same evaluation)")
    p.add_argument("--env", help="environment id or module:factory")
    p.add_argument("--seed", type=int)
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--record", nargs="?", const="", default=None, metavar="DIR",
                   help="write a recording per loading (default DIR: OUT/recordings); view with `lhd view FILE`")
    p.add_argument("--record-every", type=int, default=8, metavar="N", help="a recorded frame every N control steps")
    p.add_argument("--record-subsample", type=int, default=1, metavar="K",
                   help="keep every K-th particle in the recordings (and all in the bucket)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="environment overrides (dotted EnvConfig keys, e.g. preset=train density_range=[2700,2700]), "
                        "merged into the config's env kwargs overrides")
    from hrl.distributed import RayUnavailable, add_ray_arguments, ray_options
    add_ray_arguments(p)
    a = p.parse_args(argv)
    if a.record_every < 1 or a.record_subsample < 1:
        p.error("--record-every and --record-subsample must be >= 1")
    from hrl.config import load_eval_config
    from lhd_common.config import config_path
    ov: dict = {}
    for key, val in (("ma", a.ma), ("positions", a.positions), ("loadings", a.loadings), ("out_dir", a.out),
                     ("seed", a.seed)):
        if val is not None:
            ov[key] = val
    if a.no_progress:
        ov["progress"] = False
    try:
        if a.set:
            from hrl.config import parse_overrides
            ov["env"] = {"kwargs": {"overrides": parse_overrides(a.set)}}
        src = a.config
        if src is None:
            try:
                src = str(config_path("eval"))
            except ConfigError:
                src = None
        if a.env:  # a different env: the config file's env kwargs belong to its env, drop them
            from omegaconf import OmegaConf
            data = OmegaConf.to_container(OmegaConf.load(config_path(src)), resolve=True) if src else {}
            data = dict(data or {})
            data["env"] = {"id": a.env}
            src = data
        cfg = load_eval_config(src, ov)
    except ConfigError as e:
        print(f"lhd eval: {e}", file=sys.stderr)
        return 2
    from hrl.evaluate import evaluate
    recorder = None
    if a.record is not None:
        from pathlib import Path

        from lhd_taichi.recording import LoadingRecorder
        recorder = LoadingRecorder(Path(a.record or Path(cfg.out_dir) / "recordings"), every=a.record_every,
                                   subsample=a.record_subsample, meta={"controller": f"{cfg.positions} + {cfg.ma}"})
    try:
        m = evaluate(cfg, recorder, ray_options(a))
    except (ValueError, TypeError, KeyError, FileNotFoundError, RayUnavailable) as e:
        print(f"lhd eval: {e}", file=sys.stderr)
        return 2
    print((__import__("pathlib").Path(cfg.out_dir) / "metrics.md").read_text())
    print(json.dumps({"out_dir": cfg.out_dir, "n": m["n_all"], "failure_pct": m["failure_pct"],
                      "mass_t": m["all/mass_t/mean"]}))
    return 0
