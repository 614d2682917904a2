"""The CFL 0.7 blow-up of 23 Dec: the soil state before and after the failing physics step of loading 722 (with
material.loose_softening off, the world that blew up), pickled to /tmp/blow/blow.pkl. From the repository root:
python docs/data/loose_soft/diag.py"""
import os, pickle, sys
sys.path.insert(0, os.path.dirname(__file__))
from repro import eval_config  # noqa: E402 (also sets one thread)
from hrl.evaluate import EvalSession, protocol_plan  # noqa: E402
from soil_mpm.solver import MPMSolver  # noqa: E402

orig = MPMSolver.step
state = {"on": False}


def step(self, duration, damping=0.0):
    # from 5 s into the third loading: keep the state before each step; dump it with the state after the first
    # step whose grid speed passes 20 m/s
    pre = self.export(0) if state["on"] and "done" not in state else None
    r = orig(self, duration, damping)
    if pre is not None and self._vmax[0] > 20:
        state["done"] = True
        pickle.dump(dict(time=self.time, pre=pre, post=self.export(0), tool_host=self._tool_host[0].copy(),
                         duration=duration), open("/tmp/blow/blow.pkl", "wb"))
    return r


MPMSolver.step = step
s = EvalSession(eval_config(softening=False))
for k, rec in enumerate(s.run(protocol_plan(s.cfg)[36])):
    print(rec["index"], rec["mass"], rec.get("sim_error_message"), flush=True)
    if k == 1:
        state["on"] = True  # loading 722 next
    if k == 2:
        break
print("dumped" if state.get("done") else "no blow-up met", flush=True)
