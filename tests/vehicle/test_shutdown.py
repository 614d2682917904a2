"""A Loader left unclosed releases its physics client and temporary URDF quietly: when collected,
and at interpreter exit (no "Exception ignored in Loader.__del__ / BulletClient.__del__")."""
import gc
import os
import subprocess
import sys

from vehicle.loader import Loader

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_unclosed_loader_exits_quietly_and_removes_its_urdf():
    # M is kept alive until the last stage of interpreter teardown (module globals already None),
    # where the gym env of test_shutdown_env.py also ends up
    r = _run("import sys\nfrom vehicle.loader import Loader\n"
             "L = Loader(world='flat')\nL.step_physics()\n"
             "M = Loader()\nsys._lhd_test_kept = M\n"
             "print(L.urdf_path); print(M.urdf_path)\n")
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr, r.stderr
    paths = r.stdout.split()[-2:]
    assert all(p.endswith(".urdf") for p in paths), r.stdout
    assert not any(os.path.exists(os.path.dirname(p)) for p in paths), "temporary URDF left behind at exit"


def test_collected_or_closed_loader_releases_its_client():
    L = Loader(world="flat")
    d = os.path.dirname(L.urdf_path)
    bc = L.bc
    assert os.path.isdir(d) and bc._client >= 0
    del L
    gc.collect()
    assert not os.path.exists(d) and bc._client == -1, "a collected Loader keeps its client or URDF"
    L = Loader(world="flat")
    d, bc = os.path.dirname(L.urdf_path), L.bc
    L.close()
    L.close()  # idempotent
    assert not os.path.exists(d) and bc._client == -1 and L.bc is None
