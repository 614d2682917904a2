"""Suite-wide settings. `make test` runs the suite on two pytest-xdist workers (files
distributed whole, `--dist loadfile`): each worker is one process with one Taichi thread, so
the two workers fill the two cores instead of one process's two threads (about 1.4x on this
kind of machine, measured)."""
import os

if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("LHD_TI_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")

#: the longest files, longest first (seconds each on a cold clone, measured 2026-12-16), so that the two workers
#: end together instead of one starting a long file when the other is nearly done. `make test` passes
#: --no-loadscope-reorder: without it pytest-xdist queues the files by their number of tests instead (the
#: 4-test blade file then ran last, alone)
LONG_FIRST = ("soil/test_validation.py", "hrl/test_ray.py", "soil/test_validation_blades.py",
              "soil/test_validation_blades_raked.py", "soil/test_soil_cli.py", "hrl/test_sac_pendulum.py",
              "env/test_coupled.py", "hrl/test_resume.py", "env/test_process_vector.py", "hrl/test_options.py",
              "env/test_measure_incremental.py", "soil/test_solver.py", "env/test_demo_mp4.py", "soil/test_pool.py",
              "soil/test_zone.py")


def pytest_collection_modifyitems(session, config, items):
    def rank(item):
        path = item.nodeid.split("::")[0]
        for i, name in enumerate(LONG_FIRST):
            if path.endswith(name):
                return i
        return len(LONG_FIRST)
    items.sort(key=rank)  # stable: the order within a file and among the rest is kept
