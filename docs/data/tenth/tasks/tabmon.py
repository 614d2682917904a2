import numpy as np, sys, time
from soil_mpm import runtime
runtime.init(threads=2)
from soil_mpm import piles
from soil_mpm.config import load_soil_config
from soil_mpm.solver import MPMSolver
from soil_mpm.tools import make_bucket
from lhd_common.drift import load_drift
cfg = load_soil_config(preset="train")
mp = int(1.15 * cfg.pile.mass / (cfg.material.density - cfg.material.density_spread) / (cfg.resolution.dx ** 3 / cfg.resolution.particles_per_cell))
s = MPMSolver(1, mp, cfg, load_drift()); b=make_bucket(); s.set_tool_geometry(b)
q=np.array([[0,0,0,1.]]); v=np.array([[1.6,0,0]])
def loop(n=300_000):
    t=time.perf_counter(); x=0
    for i in range(n): x+=i*i
    return 1e3*(time.perf_counter()-t)
t_end=time.time()+float(sys.argv[1])
while time.time()<t_end:
    piles.default_pile(s, 0, "convex")
    yc, xe = s.pile_edge(0); x0 = float(np.nanmin(xe)) - 0.4
    pos=np.array([[x0,0,0.08]])
    s.set_tool_state(pos,q,v); s.step(1/128); s.set_tool_state(pos,q,v)
    tt={1:0.0,2:0.0}; nn={1:0,2:0}
    lp=loop()
    for i in range(256):
        T = 1 + (i//8)%2
        s.__dict__["step_tasks"]=T
        p = np.stack([s.tool_pose(0)[0]]); s.set_tool_state(p,q,v)
        t0=time.perf_counter(); s.step(1/128); tt[T]+=time.perf_counter()-t0; nn[T]+=1
    lp2=loop()
    print(f"{time.strftime('%H:%M:%S')} loop {lp:.1f}/{lp2:.1f} ms  T1 {1e3*tt[1]/nn[1]:.3f} T2 {1e3*tt[2]/nn[2]:.3f} T1/T2 {tt[1]/tt[2]:.2f}", flush=True)
    time.sleep(5)
