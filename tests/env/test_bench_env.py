"""`lhd bench env --repeat N`: the same dig timed N times, its figures the median run's, every run listed; a bad count
is refused. The small test pile, a few steps (seconds on 2 cores)."""
import json

import pytest

from lhd_taichi.bench import main_env


def test_repeat_reports_the_median_run_and_every_run(capsys):
    assert main_env(["--config", "env_test", "--modes", "single", "--steps", "4", "--warmup", "2",
                     "--repeat", "3"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    s = out["single"]
    runs = s["realtime_factor_runs"]
    assert len(runs) == 3 and all(r > 0 for r in runs)
    assert s["realtime_factor"] == sorted(runs)[1]
    assert set(s["phases_ms"]) >= {"soil", "pybullet", "cameras", "total"}
    # the host probe before each mode and after the last (lhd_common/host.py)
    for h in (s["host_before"], out["host_end"]):
        assert h["core_scaling"] > 0 and h["loop_ms_one"] > 0


def test_a_bad_repeat_count_is_refused(capsys):
    with pytest.raises(SystemExit) as e:
        main_env(["--config", "env_test", "--repeat", "0"])
    assert e.value.code == 2 and "--repeat must be >= 1" in capsys.readouterr().err


@pytest.mark.parametrize("args, message", [
    (["--steps", "0"], "--steps must be >= 1"),
    (["--warmup", "-1"], "--warmup must be >= 0"),
    (["--process-envs", "-1"], "--process-envs must be >= 1"),
    (["--modes", "singel"], "unknown mode(s) ['singel']"),
    (["--modes", ","], "--modes is empty"),
    (["--num-envs", "1", "--modes", "batched"], "--num-envs must be >= 2 for the batched mode"),
])
def test_bad_arguments_are_named_before_any_world_is_built(capsys, args, message):
    with pytest.raises(SystemExit) as e:
        main_env(["--config", "env_test", "--no-host-probe", *args])
    assert e.value.code == 2 and message in capsys.readouterr().err
