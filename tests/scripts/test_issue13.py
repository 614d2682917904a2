"""scripts/issue13.py's choice among snapshots: which snapshots are validated, and that the one of highest
mean validation mass is recorded (the `lhd eval` runs replaced by records written here)."""
import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _module(tmp_path, monkeypatch):
    spec = importlib.util.spec_from_file_location("issue13", ROOT / "scripts" / "issue13.py")
    m = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(m)
    monkeypatch.setattr(m, "RUNS", tmp_path / "runs")
    monkeypatch.setattr(m, "ROOT", tmp_path)
    monkeypatch.setattr(m, "CHOSEN", tmp_path / "runs" / "table" / "chosen.json")
    monkeypatch.setattr(m, "SAVED", tmp_path / "saved")
    return m


def _snapshots(tmp_path, run_dir, loadings):
    d = tmp_path / run_dir / "snapshots"
    d.mkdir(parents=True)
    for n in loadings:
        (d / f"ma_policy_L{n}.pt").write_bytes(b"")
        (d / f"mpa_policy_L{n}.pt").write_bytes(b"")


def test_snapshots_at_the_fractions_of_the_run(tmp_path, monkeypatch):
    m = _module(tmp_path, monkeypatch)
    _snapshots(tmp_path, "runs/repro_B", range(25, 576, 25))
    assert m.snapshots("runs/repro_B") == [325, 425, 500, 575]  # B's validated snapshots (577 loadings)


def test_the_highest_validation_mass_is_chosen_and_recorded(tmp_path, monkeypatch):
    m = _module(tmp_path, monkeypatch)
    _snapshots(tmp_path, "runs/repro_A", range(25, 201, 25))
    masses = {100: 7.0, 150: 8.5, 175: 8.1, 200: 7.9}
    calls = []

    def fake_run(name, args):
        calls.append(args)
        out = tmp_path / args[args.index("--out") + 1]
        out.mkdir(parents=True)
        n = int(name.rsplit("_L", 1)[1])
        (out / "loadings.jsonl").write_text("".join(
            json.dumps({"mass": 1e3 * (masses[n] + d), "duration": 10.0}) + "\n" for d in (-0.5, 0.5)))

    monkeypatch.setattr(m, "run", fake_run)
    rec = m.choose("A", "runs/repro_A", mpa=True)
    assert rec["loading"] == 150 and rec["ma"].endswith("ma_policy_L150.pt")
    assert rec["positions"] == "mpa:runs/repro_A/snapshots/mpa_policy_L150.pt"
    assert sorted(rec["candidates"]) == [100, 150, 175, 200]
    assert all("--seed" in a and a[a.index("--seed") + 1] == "777" for a in calls)  # apart from the protocol
    assert json.loads(m.CHOSEN.read_text())["A"]["loading"] == 150
    calls.clear()
    assert m.choose("A", "runs/repro_A", mpa=True)["loading"] == 150 and not calls  # recorded: not run again


def test_the_lanes_share_the_independent_protocols(tmp_path, monkeypatch):
    """Lane 1 (A) has the shorter chain: when it ends first it takes both ALC protocols, none runs twice, and
    lane 2 stops after its own chain."""
    m = _module(tmp_path, monkeypatch)
    ran = []
    monkeypatch.setattr(m, "run", lambda name, args: ran.append(name))
    monkeypatch.setattr(m, "choose", lambda name, run_dir, mpa=False, extra=(): {"ma": f"sac:{run_dir}/x.pt",
                                                                       "positions": "random"})
    m.lane1()
    assert ran == ["train_repro_A2", "train_repro_A", "protocol_A", "protocol_alc_tuned_random",
                   "protocol_alc_random"]
    ran.clear()
    m.lane2()
    assert ran == ["train_repro_C", "protocol_B", "protocol_C"]


def test_the_report_states_costs_and_tables_only_finished_protocols(tmp_path, monkeypatch):
    m = _module(tmp_path, monkeypatch)
    d = tmp_path / "runs" / "table" / "B"
    d.mkdir(parents=True)
    (d / "loadings.jsonl").write_text(json.dumps({"mass": 8e3, "duration": 14.0}) + "\n")
    (d / "eval_log.jsonl").write_text(json.dumps({"sequence": 0, "loadings": 1, "wall_s": 7.2, "cpu_s": 3.6}) + "\n"
                                      + json.dumps({"sequence": 1, "loadings": 0, "wall_s": 3.6}) + "\n")
    (tmp_path / "runs" / "repro_C").mkdir(parents=True)
    (tmp_path / "runs" / "repro_C" / "summary.json").write_text(json.dumps(
        {"loadings": 400, "cpu_hours": 2.5, "wall_s": 7200.0, "sessions": 3}))
    monkeypatch.setattr(m.subprocess, "run", lambda *a, **k: (_ for _ in ()).throw(AssertionError("compared")))
    text = m.report(tmp_path / "out").read_text()
    assert "| B | runs/table/B | 1 of 953 (not tabled) | 0.00 | 0.00 (+1 sequences unmeasured) |" in text
    assert "| C | 400 | 2.50 | 2.00 | 3 |" in text
    costs = json.loads((tmp_path / "out" / "costs.json").read_text())
    assert costs["protocols"]["B"]["cpu_h"] == 3.6 / 3600 and costs["protocols"]["B"]["wall_h"] == 10.8 / 3600


def test_saved_records_come_back_on_a_fresh_machine_and_nothing_is_overwritten(tmp_path, monkeypatch):
    m = _module(tmp_path, monkeypatch)
    for group, name, n in (("table", "B", 3), ("val40", "C_L100", 2)):
        d = tmp_path / "runs" / group / name
        d.mkdir(parents=True)
        (d / "eval_meta.json").write_text("{}")
        (d / "loadings.jsonl").write_text("{}\n" * n)
    m.CHOSEN.write_text(json.dumps({"B": {"loading": 425}}))
    assert len(m.save()) == 3
    assert (tmp_path / "saved" / "table" / "B" / "loadings.jsonl").read_text() == "{}\n" * 3
    # a fresh machine: runs/ is gone
    import shutil
    shutil.rmtree(tmp_path / "runs")
    assert len(m.restore()) == 3
    assert (tmp_path / "runs" / "val40" / "C_L100" / "loadings.jsonl").read_text() == "{}\n" * 2
    assert json.loads(m.CHOSEN.read_text())["B"]["loading"] == 425
    # runs/ ahead of the saved copy (it went on after the stop): kept as it is
    (tmp_path / "runs" / "table" / "B" / "loadings.jsonl").write_text("{}\n" * 5)
    assert m.restore() == []
    assert (tmp_path / "runs" / "table" / "B" / "loadings.jsonl").read_text() == "{}\n" * 5


def test_the_report_pairs_the_tuned_alc_before_and_after_the_settle_fix(tmp_path, monkeypatch):
    m = _module(tmp_path, monkeypatch)
    rec = lambda i, mass: json.dumps({"index": i, "mass": mass, "energy": 2e6, "duration": 15.0}) + "\n"
    (tmp_path / "saved").mkdir()
    (tmp_path / "saved" / "alc_tuned_random_before_settle_fix.jsonl").write_text(rec(0, 7000.0) + rec(1, 8000.0)
                                                                               + rec(2, 9000.0))
    d = tmp_path / "runs" / "table" / "alc_tuned_random"
    d.mkdir(parents=True)
    (d / "loadings.jsonl").write_text(rec(0, 7000.0) + rec(1, 8500.0))  # the protocol is at loading 2 of 953
    lines = m._settle_fix_check()
    assert "| mass [t] | 7.500 | 7.750 | +0.250 (0.250) |" in lines
    assert "2 loadings in common; 1 of them loaded the same mass to the bit." in lines


def test_a_spent_training_run_is_not_started_again(tmp_path, monkeypatch):
    m = _module(tmp_path, monkeypatch)
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "r.yaml").write_text("out_dir: runs/r\nmax_cpu_hours: 3.0\ntotal_loadings: 3000\n")
    assert m.train("configs/r.yaml")[1][:2] == ["train", "configs/r.yaml"]  # no run yet: it starts
    (tmp_path / "runs" / "r").mkdir(parents=True)
    (tmp_path / "runs" / "r" / "summary.json").write_text(json.dumps({"loadings": 400, "cpu_hours": 2.1}))
    assert m.train("configs/r.yaml") is not None                           # part-way: it resumes
    (tmp_path / "runs" / "r" / "summary.json").write_text(json.dumps({"loadings": 602, "cpu_hours": 3.0}))
    assert m.train("configs/r.yaml") is None                               # budget spent: skipped


def test_a_fresh_machine_unpacks_the_training_runs_it_lost(tmp_path, monkeypatch):
    m = _module(tmp_path, monkeypatch)
    import hrl.export
    calls = []

    def fake_unpack(src, dst):
        calls.append((Path(src).relative_to(tmp_path).as_posix(), Path(dst).name))
        (Path(dst) / "checkpoints").mkdir(parents=True)
        (Path(dst) / "checkpoints" / "last.pt").write_bytes(b"")
        return {"loadings": 1, "cpu_hours": 0.1}

    monkeypatch.setattr(hrl.export, "unpack", fake_unpack)
    monkeypatch.setattr(m, "SHIPPED", {"repro_B": "models/B"})
    monkeypatch.setattr(m, "TRAIN_SAVED", {"repro_A2": 10**9, "repro_A": 50})
    for src in ("models/B", "saved/train/repro_A2"):
        (tmp_path / src).mkdir(parents=True)
        (tmp_path / src / "resume.pt").write_bytes(b"")
    m.restore()
    assert sorted(calls) == [("models/B", "repro_B"), ("saved/train/repro_A2", "repro_A2")]  # repro_A: none saved
    calls.clear()
    m.restore()            # the runs are there now: nothing is unpacked over them
    assert calls == []
