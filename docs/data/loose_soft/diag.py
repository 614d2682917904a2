"""The CFL 0.7 blow-up of 23 Dec: the soil state before and after the failing physics step (/tmp/blow/blow.pkl)."""
import json, os, sys, time, math, pickle
os.makedirs("/tmp/blow", exist_ok=True)  # scratch: the eval ledger and the dump
import numpy as np
os.environ.setdefault("LHD_TI_THREADS", "1")
from threadpoolctl import threadpool_limits
threadpool_limits(1, "blas")
from soil_mpm.solver import MPMSolver
from hrl.config import load_eval_config
from hrl.evaluate import EvalSession, protocol_plan
orig = MPMSolver.step
state = {"on": False}
def step(self, duration, damping=0.0):
    t = self.time
    snap = None
    if state["on"] and t > 28.78:
        snap = self.env_snapshot(0)
        snap["_solver"] = dict(lead=self._lead, count=self._substep_count, stamp=self._stamp, time=self.time)
        pre = self.export(0)
    r = orig(self, duration, damping)
    if snap is not None and self._vmax[0] > 20 and "done" not in state:
        state["done"] = 1
        post = self.export(0)
        pickle.dump(dict(snap=snap, pre=pre, post=post, duration=duration), open("/tmp/blow/blow.pkl", "wb"))
        # replay substep by substep
        self.restore_env(0, snap)
        self._lead, self._substep_count, self._stamp = snap["_solver"]["lead"], snap["_solver"]["count"], snap["_solver"]["stamp"]
        print("replay dt", self.stable_dt(self.gravity * duration), flush=True)
    return r
MPMSolver.step = step
cfg = load_eval_config("configs/eval.yaml", {"ma": "alc:configs/alc_tuned_23dec.yaml", "positions": "random",
                                             "out_dir": "/tmp/blow/out", "progress": False})
item = protocol_plan(cfg)[36]
s = EvalSession(cfg)
for k, rec in enumerate(s.run(item)):
    print(rec["index"], rec["mass"], rec.get("sim_error_message"), flush=True)
    if k == 1:
        state["on"] = True
    if k == 2:
        break
