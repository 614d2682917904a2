"""The state the seventh sitting's probes time: `lhd bench soil`'s push (train preset, the bucket pushed at 1.6 m/s into
the convex pile's toe in 1/128 s steps) after `steps` steps. Used by stressbench.py, projbench.py, gatherbench.py and
split.py (run them from the repository root with docs/data/seventh on the path, e.g. `PYTHONPATH=.:docs/data/seventh`)."""
import numpy as np

STEP = 1.0 / 128


def start_push(threads: int = 1, preset: str = "train"):
    """A solver with the default pile and the bucket at the toe, stepped once; returns (solver, quat, vel)."""
    from soil_mpm import piles, runtime
    runtime.init(threads=threads)
    from lhd_common.drift import load_drift
    from soil_mpm.config import load_soil_config
    from soil_mpm.solver import MPMSolver
    from soil_mpm.tools import make_bucket
    s = MPMSolver(1, 40000, load_soil_config(preset=preset), load_drift())
    piles.default_pile(s, 0, "convex")
    s.set_tool_geometry(make_bucket())
    yc, xe = s.pile_edge(0)
    pos = np.array([[float(np.nanmin(xe)) - 0.4, 0.0, 0.08]])
    quat, vel = np.array([[0, 0, 0, 1.0]]), np.array([[1.6, 0, 0]])
    s.set_tool_state(pos, quat, vel)
    s.step(STEP)
    return s, quat, vel


def push_step(s, quat, vel):
    """One step of the push (the pose carried over from the last step, as the bench does); returns the step's result."""
    s.set_tool_state(np.stack([s.tool_pose(0)[0]]), quat, vel)
    return s.step(STEP)


def snapshot(steps: int, threads: int = 1):
    """The solver after `steps` steps of the push."""
    s, quat, vel = start_push(threads)
    for _ in range(steps):
        push_step(s, quat, vel)
    return s
