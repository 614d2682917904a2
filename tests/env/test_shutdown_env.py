"""A new user's script: gym.make + check_env, then exit without close(). Nothing may be printed
as a traceback at interpreter exit (issue 16)."""
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = """
import gymnasium as gym
from gymnasium.utils.env_checker import check_env
import lhd_taichi
env = gym.make("lhd/Mucking-v0", config="env_test")
check_env(env.unwrapped, skip_render_check=True)
print("checked")
"""


def test_unclosed_env_exits_without_traceback():
    r = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, capture_output=True, text=True, timeout=600,
                       env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert r.returncode == 0, r.stderr[-3000:]
    assert "checked" in r.stdout
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr, r.stderr[-3000:]
