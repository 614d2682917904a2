"""`--ray` (hrl/distributed.py, docs/ray.md) on a local Ray started and shut down here (ray.init(num_cpus=2)):
the evaluation's records equal the serial run's bit for bit, merged in plan order; a worker killed mid-loading is
restarted and its sequence redone, the run complete and correct; a driver killed mid-run and started again runs
only what was missing; tune-alc on Ray gives the serial scores and resumes mid-generation without redoing an
evaluation; SAC training with rollout workers counts its policy staleness and resumes; an unreachable address is
named. The world is the small test world (configs/env_test.yaml) with 4 s loadings, but for the fault tests (a
worker or the driver killed), which run on the toy env of hrl/testing.py: what they check is the executor's."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray")

ROOT = Path(__file__).resolve().parents[2]
#: the small test world, loadings cut at 4 s (64 control steps: the bucket reaches the pile), random positions
#: (seeded per sequence): every loading's record differs, so equal records mean the same physics, loading by loading
ENV = {"id": "lhd/Mucking-v0",
       "kwargs": {"config": "env_test", "overrides": {"max_duration": 4.0, "pile": {"loadings_per_pile": 1000000}}}}
EVAL = {"env": ENV, "ma": "alc", "positions": "random", "loadings": 4, "loadings_per_pile": 2, "progress": False}


@pytest.fixture(scope="module")
def local_ray():
    os.environ.setdefault("TI_OFFLINE_CACHE_FILE_PATH", str(ROOT / ".cache" / "taichi"))
    from hrl.distributed import SLOW_MACHINE_ENV
    for k, v in SLOW_MACHINE_ENV.items():
        os.environ.setdefault(k, v)
    # Ray starts its workers at niceness 15 (its `worker_niceness`): beside the suite's other
    # pytest worker (niceness 0) they got almost no CPU and these tests took half an hour
    os.environ.setdefault("RAY_worker_niceness", "0")
    ray.init(num_cpus=2, include_dashboard=False, logging_level="warning")
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()


def _eval_cfg(out, **kw):
    from hrl.config import load_eval_config
    return load_eval_config(None, {**EVAL, "out_dir": str(out), **kw})


def _records(out) -> list[dict]:
    return [json.loads(line) for line in open(Path(out) / "loadings.jsonl")]


def _log(out) -> list[dict]:
    return [json.loads(line) for line in open(Path(out) / "eval_log.jsonl")]


@pytest.fixture(scope="module")
def serial_one_world(tmp_path_factory):
    """The serial run as `lhd eval` does it: every sequence in one world, in order."""
    from hrl.evaluate import run_protocol
    return run_protocol(_eval_cfg(tmp_path_factory.mktemp("serial")))


@pytest.fixture(scope="module")
def serial_records(serial_one_world, tmp_path_factory):
    """The reference: every sequence in a fresh world (the serial executor's code, EvalSession.run). Sequence 0
    is the one-world run's (a fresh world there too); sequence 1 runs in a world of its own."""
    from hrl.evaluate import EvalSession, protocol_plan
    cfg = _eval_cfg(tmp_path_factory.mktemp("fresh"))
    item = protocol_plan(cfg)[1]
    session = EvalSession(cfg)
    try:
        recs = serial_one_world[:2] + list(session.run(item))
    finally:
        session.close()
    assert [r["index"] for r in recs] == [0, 1, 2, 3] and [r["sequence"] for r in recs] == [0, 0, 1, 1]
    assert len({r["pile"] for r in recs}) == 2 and all(r["steps"] > 0 for r in recs)
    assert len({(r["energy"], r["position_error"]) for r in recs}) == 4  # no two loadings alike
    return recs


#: the fault tests' evaluation: the toy env (hrl/testing.py), 20 ms a step so that a run can be killed
#: mid-sequence, 3 sequences of 2 loadings; the physics' equality with serial is test_eval_on_ray's
TOY = {"env": {"id": "hrl.testing:make_toy_env", "kwargs": {"step_delay_s": 0.02}}, "ma": "py:hrl.testing:make_toy_alc",
       "positions": "random", "loadings": 6, "loadings_per_pile": 2, "progress": False}


@pytest.fixture(scope="module")
def toy_serial(tmp_path_factory):
    from hrl.config import load_eval_config
    from hrl.evaluate import run_protocol
    out = tmp_path_factory.mktemp("toy")
    recs = run_protocol(load_eval_config(None, {**TOY, "out_dir": str(out)}))
    assert [r["index"] for r in recs] == list(range(6)) and len({r["energy"] for r in recs}) == 6
    log = _log(out)
    assert [x["sequence"] for x in log] == [0, 1, 2] and all(0 < x["cpu_s"] for x in log)  # each sequence's cost
    return recs


def _toy_cfg(out, **kw):
    from hrl.config import load_eval_config
    return load_eval_config(None, {**TOY, "out_dir": str(out), **kw})


def test_a_world_carries_no_history_across_piles(serial_one_world, serial_records):
    """Until 2026-12-16 a pile load was followed by a dump of the bucket's contents at the last loading's final
    pose, out of the new pile: sequence 1 after sequence 0 loaded 3314 kg against 4383 kg in a fresh world."""
    assert serial_one_world[:2] == serial_records[:2]  # the first sequence: a fresh world in both
    assert serial_one_world == serial_records


def test_eval_on_ray_gives_the_serial_records(local_ray, serial_records, tmp_path):
    from hrl.evaluate import run_protocol
    recs = run_protocol(_eval_cfg(tmp_path), ray={"address": "auto", "workers": 2})
    assert recs == serial_records  # every field, floats bit for bit, in plan order
    assert _records(tmp_path) == serial_records
    log = _log(tmp_path)
    assert sorted(x["sequence"] for x in log) == [0, 1] and {x["executor"] for x in log} == {"ray"}
    assert len({x["worker"] for x in log}) == 2  # one sequence per worker, in parallel
    assert all(0 < x["cpu_s"] for x in log)  # the sequence's CPU time in its worker: the protocol's cost
    assert not (tmp_path / "loadings.ahead.jsonl").exists()


def test_worker_killed_mid_loading_is_redone(local_ray, toy_serial, tmp_path):
    from hrl.evaluate import run_protocol
    marker = tmp_path / "killed.pid"
    recs = run_protocol(_toy_cfg(tmp_path / "ev", ma=f"py:hrl.testing:make_kill_once_toy:{marker}"),
                        ray={"address": "auto", "workers": 2})
    killed = int(marker.read_text())  # a worker did die (SIGKILL), at step 5 of its first loading
    assert recs == toy_serial  # its sequence was run again from its fresh pile, the rest untouched
    log = _log(tmp_path / "ev")
    assert sorted(x["sequence"] for x in log) == [0, 1, 2]
    assert all(int(x["worker"].rsplit(":", 1)[1]) != killed for x in log)


def test_driver_killed_and_restarted_resumes(local_ray, toy_serial, tmp_path):
    """`lhd eval --ray ADDRESS` in a subprocess, SIGKILLed once its first sequence is on disk; the same evaluation
    run again completes without running that sequence again, and the records are the serial ones."""
    cfg = dict(TOY, out_dir=str(tmp_path / "ev"))
    (tmp_path / "eval.yaml").write_text(json.dumps(cfg))
    env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=str(ROOT / ".cache" / "taichi"), MPLBACKEND="Agg")
    proc = subprocess.Popen([sys.executable, "-m", "lhd_taichi.cli", "eval", str(tmp_path / "eval.yaml"),
                             "--ray", local_ray, "--ray-workers", "1", "--no-progress"], cwd=ROOT, env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    log_path = tmp_path / "ev" / "eval_log.jsonl"  # written after the sequence's records
    t0 = time.time()
    try:
        while not (log_path.exists() and log_path.read_text().count("\n") >= 1):
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            assert time.time() - t0 < 120, "the first sequence never arrived"
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    before = _records(tmp_path / "ev")
    done_before = {x["sequence"] for x in _log(tmp_path / "ev")}
    assert before == toy_serial[:2] and done_before == {0}  # a sequence takes about 1.5 s: killed inside the 2nd
    from hrl.evaluate import run_protocol
    recs = run_protocol(_toy_cfg(tmp_path / "ev"), ray={"address": "auto", "workers": 2})
    assert recs == toy_serial
    runs = [x["sequence"] for x in _log(tmp_path / "ev")]
    assert sorted(runs) == [0, 1, 2]  # sequence 0 ran once: the restart did not redo it


def test_ledger_merges_out_of_order_sequences_and_survives_a_torn_ahead_file(tmp_path):
    """The plan-order merge on its own (no Ray, no world): sequence 2 done before 0 and 1 waits in the ahead file;
    a torn ahead line loses only its own sequence; a restart sees exactly what is left."""
    from hrl.evaluate import Ledger
    cfg = _eval_cfg(tmp_path, loadings=7, env={"id": "hrl.testing:make_toy_env"})
    led = Ledger(cfg)
    plan = led.plan
    assert [(p.first, p.stop) for p in plan] == [(0, 2), (2, 4), (4, 6), (6, 7)]

    def recs(item):
        return [{"index": i, "sequence": item.sequence, "x": i * 1.5} for i in item.indices]
    led.commit(plan[2], recs(plan[2]))
    led.commit(plan[3], recs(plan[3]))
    assert led.recs == [] and [it.sequence for it in Ledger(cfg).todo()] == [0, 1]
    led.commit(plan[0], recs(plan[0]))
    assert [r["index"] for r in led.recs] == [0, 1]
    with open(tmp_path / "loadings.ahead.jsonl", "a") as f:
        f.write('{"index": 2, "seq')  # a torn line (a kill during a write)
    again = Ledger(cfg)
    assert [it.sequence for it in again.todo()] == [1]
    again.commit(plan[1], recs(plan[1]))
    assert [r["index"] for r in again.recs] == list(range(7)) and again.complete
    assert [r["index"] for r in _records(tmp_path)] == list(range(7))
    assert not (tmp_path / "loadings.ahead.jsonl").exists()
    with pytest.raises(ValueError, match="sequence 1"):
        Ledger(cfg).commit(plan[1], recs(plan[0]))


# ---- lhd tune-alc -----------------------------------------------------------------------------------------------
def _tune_args(tmp_path, name, *extra):
    return ["--config", "env_test", "--set", "max_duration=1.0", "--generations", "1", "--popsize", "8",
            "--piles", "1", "--loadings", "1", "--state", str(tmp_path / name / "state.pkl"),
            "--out", str(tmp_path / name / "tuned.yaml"), *extra]


def test_tune_alc_on_ray_scores_as_serial(local_ray, tmp_path):
    from lhd_taichi import alc_tuning as t
    assert t.main(_tune_args(tmp_path, "serial", "--workers", "1")) == 0
    assert t.main(_tune_args(tmp_path, "ray", "--ray", "auto", "--ray-workers", "2")) == 0

    def evals(name):
        return sorted((json.loads(line) for line in open(tmp_path / name / "evaluations.jsonl")),
                      key=lambda d: str(d["candidate"]))
    s, r = evals("serial"), evals("ray")
    assert len(s) == 9 and all(d["errors"] == 0 for d in s)
    assert s == r  # 8 candidates + the incumbent: the same params, scores and metrics
    assert not (tmp_path / "ray" / "state.pkl.jobs.jsonl").exists()


def _fake_loadings(cfg, params, plan, loadings, env=None):
    """tests/hrl/test_recipe.py's stand-in objective (mass peaks at f_ref = 1e5 N)."""
    out = []
    for shape, seed in plan:
        rng = np.random.default_rng(seed)
        for k in range(loadings):
            m = 12e3 - 4e3 * np.log(params["f_ref"] / 1.0e5) ** 2 + rng.normal(0, 200)
            out.append({"mass": m, "duration": 12.0, "energy": 1.5e6, "failure": False})
    return out


def test_tune_alc_killed_mid_generation_resumes_without_redoing(tmp_path, monkeypatch):
    import pickle

    from lhd_taichi import alc_tuning as t
    monkeypatch.setattr(t, "_worker_env", lambda: None)
    calls = []

    def counting(cfg, params, plan, loadings, env=None):
        calls.append(params["f_ref"])
        if len(calls) == 13:  # generation 1, its 5th evaluation: the run is killed
            raise KeyboardInterrupt
        return _fake_loadings(cfg, params, plan, loadings)
    monkeypatch.setattr(t, "run_loadings", counting)
    args = ["--generations", "3", "--piles", "1", "--loadings", "1", "--workers", "1"]
    with pytest.raises(KeyboardInterrupt):
        t.main(args + ["--state", str(tmp_path / "a" / "state.pkl"), "--out", str(tmp_path / "a" / "t.yaml")])
    assert len(calls) == 13
    st = pickle.load(open(tmp_path / "a" / "state.pkl", "rb"))
    assert st["gen"] == 1 and st["pending"]["gen"] == 1
    assert len(open(tmp_path / "a" / "state.pkl.jobs.jsonl").readlines()) == 3  # gen 1's jobs before the kill
    calls.clear()
    monkeypatch.setattr(t, "run_loadings", lambda *a, **k: (calls.append(a[1]["f_ref"]), _fake_loadings(*a))[1])
    assert t.main(["--resume", "--generations", "3", "--state", str(tmp_path / "a" / "state.pkl")]) == 0
    assert len(calls) == 9 - 3 + 9  # the rest of generation 1, then generation 2: nothing evaluated twice
    assert t.main(args + ["--state", str(tmp_path / "b" / "state.pkl"), "--out", str(tmp_path / "b" / "t.yaml")]) == 0
    a, b = (pickle.load(open(tmp_path / d / "state.pkl", "rb")) for d in ("a", "b"))
    strip = [{k: v for k, v in h.items() if k != "wall_s"} for h in a["history"]]
    assert strip == [{k: v for k, v in h.items() if k != "wall_s"} for h in b["history"]]  # = uninterrupted
    assert a["incumbent"]["params"] == b["incumbent"]["params"]


# ---- lhd train --ray (kind sac) ---------------------------------------------------------------------------------
def _train_cfg(tmp_path, total, tiny):
    from hrl.config import load_train_config
    # the tiny MA of tests/hrl/conftest.py through its fixture (a `from conftest import` picks whichever
    # conftest module another test directory put on sys.path first)
    return load_train_config({"kind": "sac", "seed": 0, "out_dir": str(tmp_path / "run"), "progress": False,
                                    "env": {"id": "hrl.testing:make_toy_env", "kwargs": {"max_steps": 30}},
                                    "total_steps": total, "checkpoint_every": 100, "log_every": 50,
                                    "ma": tiny(tmp_path)["ma"]})


def test_train_sac_with_ray_rollout_workers(local_ray, tmp_path, tiny):
    from hrl.cli import train
    r = train(_train_cfg(tmp_path, 150, tiny), ray={"address": "auto", "workers": 2})
    assert r["steps"] >= 150 and r["ray_workers"] == 2 and r["ray_episodes"] == r["episodes"] >= 5
    # two workers: an episode's policy lags by the episodes inserted since its weights: about W when the
    # workers run at the same pace, more when one starts late or runs slower (measured up to 5 here with
    # the Ray workers at niceness 0), never all of them
    assert 0 < r["ray_staleness_mean"] <= r["ray_staleness_max"] < r["ray_episodes"]
    from hrl import checkpoint as ckpt
    st = ckpt.load(tmp_path / "run" / "checkpoints" / "last.pt")
    assert st["counters"]["ray_episodes"] == r["ray_episodes"]
    assert st["agents"]["ma"]["buffer"]["size"] == r["steps"]  # every transition of every episode, once
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    ea = EventAccumulator(str(tmp_path / "run" / "tb"))
    ea.Reload()
    assert len(ea.Scalars("ray/staleness")) == r["ray_episodes"]
    r2 = train(_train_cfg(tmp_path, 300, tiny), resume=True, ray={"address": "auto", "workers": 2})
    assert r2["steps"] >= 300 and r2["ray_episodes"] > r["ray_episodes"]


# ---- lhd train --ray (kind options) -----------------------------------------------------------------------------
def test_train_options_with_ray_rollout_workers(local_ray, tmp_path, tiny):
    """The options trainer on Ray, stage 3's shape (the MPA and the MA both learning; the MPA's scripted-rule
    loadings first, in the learner): every worker loading enters the learner's buffers once, the MA is updated
    steps x updates_per_step times, the workers' CPU time is counted, staleness is logged, and a resume goes on."""
    from hrl.cli import train
    from hrl.config import load_train_config

    def cfg(total):
        raw = tiny(tmp_path / "o", total_loadings=total, checkpoint_every=3, high_level="mpa", train_ma=True,
                   train_mpa=True, mpa_prior_controller="fixed:1.5", mpa_prior_loadings=2, mpa_pretrain_updates=20)
        raw["mpa"]["sac"].update(prior_fraction=0.5, prior_buffer_size=50)
        return load_train_config(raw)
    r = train(cfg(8), ray={"address": "auto", "workers": 2})
    assert r["loadings"] == 8 and r["ray_episodes"] == 6  # 2 scripted-rule loadings here, then 6 on the workers
    assert r["mpa_prior_loadings"] == 2 and r["mpa_pretrain_updates"] == 20 and r["ray_worker_cpu_s"] > 0
    assert 0 < r["ray_staleness_sum"] and r["ray_staleness_max"] < r["ray_episodes"]
    from hrl import checkpoint as ckpt
    st = ckpt.load(tmp_path / "o" / "checkpoints" / "last.pt")
    assert st["agents"]["ma"]["buffer"]["size"] == r["steps"]  # every step of every loading, once
    assert st["agents"]["mpa"]["buffer"]["size"] == 6 and st["agents"]["mpa"]["prior"]["size"] == 2
    # the MA's updates: learning_starts 50 of 30-step loadings, then one update per step (the serial count)
    assert 0 < r["ma_updates"] <= r["steps"] and r["mpa_updates"] > 0
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    ea = EventAccumulator(str(tmp_path / "o" / "tb"))
    ea.Reload()
    assert len(ea.Scalars("ray/staleness")) == 6 and len(ea.Scalars("loading/mass_t")) == 8
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["cpu_hours"] * 3600 > r["ray_worker_cpu_s"]  # the learner's and the workers' CPU
    r2 = train(cfg(12), resume=True, ray={"address": "auto", "workers": 2})
    assert r2["loadings"] == 12 and r2["ray_episodes"] == 10 and r2["sessions"] == 2


def test_every_loader_config_gives_a_valid_rollout_worker_config():
    """A Ray rollout worker's config (no prior, no pre-training, acting-sized buffers, the learner's network
    shapes) passes validation for every shipped options config: it did not for those that pre-train (the
    worker refused to start: 'pretrain_updates needs a prior')."""
    from hrl.config import load_train_config
    from hrl.distributed import worker_config
    names = []
    for f in sorted((ROOT / "configs").glob("*.yaml")):
        if not f.name.startswith(("train_", "repro_")):
            continue
        cfg = load_train_config(str(f))
        if cfg.kind != "options":
            continue
        w = worker_config(cfg, {"ma": cfg.ma, "mpa": cfg.mpa})
        assert w.pretrain_updates == 0 and w.prior_loadings == 0 and w.init_ma is None and w.ma.sac.prior_fraction == 0
        assert w.teacher == cfg.teacher and w.ma.net == cfg.ma.net and w.env == cfg.env
        names.append(f.name)
    assert {"repro_B.yaml", "repro_C.yaml", "train_A.yaml", "train_residual_B_noimage.yaml"} <= set(names)


# ---- bad input --------------------------------------------------------------------------------------------------
def test_unreachable_ray_address_is_named(tmp_path, capsys):
    from hrl.cli import eval_main, train_main
    rc = eval_main(["--env", "hrl.testing:make_toy_env", "--ma", "py:hrl.testing:make_toy_alc", "--loadings", "2",
                    "--out", str(tmp_path / "e"), "--no-progress", "--ray", "127.0.0.1:9"])
    err = capsys.readouterr().err
    assert rc == 2 and "127.0.0.1:9" in err and "no Ray head node reachable" in err
    rc = eval_main(["--env", "hrl.testing:make_toy_env", "--loadings", "2", "--out", str(tmp_path / "f"),
                    "--ray", "nonsense"])
    assert rc == 2 and "HOST:PORT" in capsys.readouterr().err
    from lhd_taichi import alc_tuning as t
    with pytest.raises(SystemExit, match="127.0.0.1:9"):
        t.main(["--ray", "127.0.0.1:9", "--state", str(tmp_path / "s.pkl"), "--out", str(tmp_path / "o.yaml")])
    assert train_main(["configs/train_pendulum.yaml", "--out", str(tmp_path / "t"), "--ray", "127.0.0.1:9"]) == 2
    assert "127.0.0.1:9" in capsys.readouterr().err
    rc = train_main(["configs/train_ppo.yaml", "--out", str(tmp_path / "o"), "--ray", "auto"])
    assert rc == 2 and "kind 'ppo' does not run on Ray" in capsys.readouterr().err
