"""Suite-wide settings. `make test` runs the suite on two pytest-xdist workers (files
distributed whole, `--dist loadfile`): each worker is one process with one Taichi thread, so
the two workers fill the two cores instead of one process's two threads (about 1.4x on this
kind of machine, measured)."""
import os

if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("LHD_TI_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")

#: the longest files (minutes each, measured): run first, so that the two workers end together
#: instead of one worker starting a long file when the other is nearly done
LONG_FIRST = ("soil/test_validation.py", "soil/test_validation_blades.py", "env/test_demo_mp4.py",
              "soil/test_soil_cli.py", "env/test_coupled.py", "env/test_process_vector.py", "hrl/test_ray.py")


def pytest_collection_modifyitems(session, config, items):
    def rank(item):
        path = item.nodeid.split("::")[0]
        for i, name in enumerate(LONG_FIRST):
            if path.endswith(name):
                return i
        return len(LONG_FIRST)
    items.sort(key=rank)  # stable: the order within a file and among the rest is kept
