"""Reproduce the CFL 0.7 blow-up of 23 Dec: eval sequence 36 (convex), loadings 720.. (argv: sequence, loadings), one thread.
Run from the repository root: python docs/data/loose_soft/repro.py 36 3 [off]; `off` runs it with
material.loose_softening off, the world that blew up (loading 722, 5.6 s in)."""
import json, os, sys, time
os.makedirs("/tmp/blow", exist_ok=True)  # scratch: the eval ledger and the dump
os.environ.setdefault("LHD_TI_THREADS", "1")
from threadpoolctl import threadpool_limits
threadpool_limits(1, "blas")
from hrl.config import load_eval_config
from hrl.evaluate import EvalSession, protocol_plan


def eval_config(softening: bool):
    """The protocol's config on the 23 Dec world of the blow-up: CFL 0.7 (the train presets' 0.8 since 24 Dec)."""
    soil = {"resolution": {"cfl": 0.7}, **({} if softening else {"material": {"loose_softening": False}})}
    return load_eval_config("configs/eval.yaml", {"ma": "alc:configs/alc_tuned_23dec.yaml", "positions": "random",
                                                  "out_dir": "/tmp/blow/out", "progress": False,
                                                  "env": {"kwargs": {"overrides": {"soil_overrides": soil}}}})


if __name__ == "__main__":
    cfg = eval_config(softening=sys.argv[3:4] != ["off"])
    seq = int(sys.argv[1]) if len(sys.argv) > 1 else 36
    upto = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    item = protocol_plan(cfg)[seq]
    print(item, flush=True)
    s = EvalSession(cfg)
    t0 = time.time()
    for k, rec in enumerate(s.run(item)):
        print(json.dumps({k: rec.get(k) for k in ("index", "mass", "duration", "sim_error", "sim_error_message")}),
              round(time.time() - t0, 1), flush=True)
        if k + 1 >= upto:
            break
