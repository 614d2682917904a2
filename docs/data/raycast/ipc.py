"""The process env's IPC: a `call` round trip and a step's wall and main-process CPU with two idle workers:
.venv/bin/python docs/data/raycast/ipc.py"""
import time, numpy as np
from lhd_taichi.async_vector import ProcessVectorEnv
if __name__ == "__main__":
    venv = ProcessVectorEnv(2, "env", seed=0)
    venv.reset(seed=0, options={"target_y": 0.0})
    for name, f in [("call measurements", lambda: venv.call("measurements")), ("call profile_snapshot", lambda: venv.call("profile_snapshot"))]:
        f()
        t0 = time.perf_counter(); c0 = time.process_time()
        for _ in range(200): f()
        print(name, round(1e3 * (time.perf_counter() - t0) / 200, 3), "ms wall", round(1e3 * (time.process_time() - c0) / 200, 3), "ms main CPU")
    a = np.zeros((2, 4))
    venv.step(a)
    t0 = time.perf_counter(); c0 = time.process_time()
    for _ in range(50): venv.step(a)
    print("step", round(1e3 * (time.perf_counter() - t0) / 50, 3), "ms wall", round(1e3 * (time.process_time() - c0) / 50, 3), "ms main CPU")
    venv.close()
