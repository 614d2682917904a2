"""`lhd export`: a trained run shipped as a small model directory that acts and resumes."""
import json

import numpy as np

from hrl.config import load_train_config
from hrl.controllers import load_loading_controller
from hrl.export import export, main
from hrl.options import OptionsTrainer


def test_export_ships_policy_curve_and_light_resume(tmp_path, tiny):
    run = tmp_path / "run"
    tr = OptionsTrainer(load_train_config(tiny(run, total_loadings=4, checkpoint_every=2)))
    tr.train()
    info = export(run, tmp_path / "model", title="toy")
    model = tmp_path / "model"
    for f in ("ma_policy.pt", "resume.pt", "config.yaml", "info.json", "curve.png"):
        assert (model / f).is_file(), f
    assert info["loadings"] == 4 and info["env_steps"] == tr.counters["steps"] and info["sessions"] == 1
    assert info["cpu_hours"] > 0 and json.loads((model / "info.json").read_text())["loadings"] == 4
    # the light checkpoint holds no replay buffer (the full one does) ...
    from hrl import checkpoint as ckpt
    assert "buffer" in ckpt.load(run / "checkpoints" / "last.pt")["agents"]["ma"]
    assert "buffer" not in ckpt.load(model / "resume.pt")["agents"]["ma"]
    # ... and resumes: same networks, counters carried on, buffers empty
    (run / "fresh" / "checkpoints").mkdir(parents=True)
    (run / "fresh" / "checkpoints" / "last.pt").write_bytes((model / "resume.pt").read_bytes())
    tr2 = OptionsTrainer(load_train_config(tiny(run / "fresh", total_loadings=5, checkpoint_every=2)))
    assert tr2.restore()
    assert tr2.counters["loadings"] == 4 and len(tr2.ma.buffer) == 0
    for a, b in zip(tr.ma.actor.parameters(), tr2.ma.actor.parameters()):
        assert np.array_equal(a.detach().numpy(), b.detach().numpy())
    # the shipped policy is a loading controller
    ctl = load_loading_controller(f"sac:{model}")
    env = tr.env
    obs, _ = env.reset(seed=0, options={"target_y": 0.0})
    ctl.reset(0.0)
    assert env.action_space.contains(np.asarray(ctl.act(obs), np.float32))


def test_export_of_a_missing_run_names_it(tmp_path, capsys):
    assert main([str(tmp_path / "nope"), str(tmp_path / "m")]) == 2
    assert "checkpoints/last.pt" in capsys.readouterr().err


def test_read_scalars_drops_a_killed_runs_steps_past_its_checkpoint(tmp_path):
    """A run checkpointed at step 20 and killed at 30, then resumed from 20 (SummaryWriter(purge_step=20), as the
    trainer does): the killed run's events after 20 are gone, its event at 20 (the checkpointed loading) stays,
    for tags the resumed run logs again and for tags it does not."""
    import time

    from torch.utils.tensorboard import SummaryWriter

    from hrl.export import read_scalars
    w = SummaryWriter(str(tmp_path))
    for step in (10, 20, 30):
        w.add_scalar("loading/mass_t", step / 10, step)
    w.add_scalar("ma/loss", 1.0, 15)
    w.add_scalar("ma/loss", 2.0, 25)
    w.close()
    time.sleep(1.1)  # the files are ordered by the second in their names
    w = SummaryWriter(str(tmp_path), purge_step=20)
    for step in (35, 45):
        w.add_scalar("loading/mass_t", step / 10, step)
    w.close()
    d = read_scalars(tmp_path)
    assert d["loading/mass_t"][0].tolist() == [10, 20, 35, 45]
    assert d["loading/mass_t"][1].tolist() == [1.0, 2.0, 3.5, 4.5]
    assert d["ma/loss"][0].tolist() == [15]


def test_export_of_a_snapshot_ships_that_snapshots_policies(tmp_path, tiny):
    run = tmp_path / "run"
    OptionsTrainer(load_train_config(tiny(run, total_loadings=4, checkpoint_every=2, policy_snapshot_every=2))).train()
    info = export(run, tmp_path / "model", snapshot=2)
    assert info["policy_loading"] == 2 and info["loadings"] == 4  # the policies of loading 2, the counters of 4
    assert (tmp_path / "model" / "ma_policy.pt").read_bytes() == (run / "snapshots" / "ma_policy_L2.pt").read_bytes()
    assert (tmp_path / "model" / "ma_policy.pt").read_bytes() != (run / "ma_policy.pt").read_bytes()
    assert main([str(run), str(tmp_path / "m3"), "--snapshot", "3"]) == 2  # no snapshot there: named, nothing written
    assert not (tmp_path / "m3").exists()


def test_unpack_rebuilds_the_run_a_fresh_machine_lost(tmp_path, tiny):
    from hrl import checkpoint as ckpt
    from hrl.export import unpack
    run = tmp_path / "run"
    tr = OptionsTrainer(load_train_config(tiny(run, total_loadings=4, checkpoint_every=2, policy_snapshot_every=2)))
    tr.train()
    export(run, tmp_path / "model", snapshot=2, with_log=True, snapshot_stride=4)
    assert sorted(p.name for p in (tmp_path / "model" / "snapshots").iterdir()) == ["ma_policy_L4.pt"]
    assert (tmp_path / "model" / "tb").is_dir()
    back = tmp_path / "back"
    summary = unpack(tmp_path / "model", back)
    assert summary["loadings"] == 4 and (back / "snapshots" / "ma_policy_L4.pt").is_file()
    # the last policy (not the shipped snapshot's): the same file content as the run's own ma_policy.pt
    a, b = ckpt.load(run / "ma_policy.pt"), ckpt.load(back / "ma_policy.pt")
    assert set(a) == set(b)
    for k, v in a["actor"].items():
        assert np.array_equal(v.numpy(), b["actor"][k].numpy())
    # it acts, and resumes (buffers empty, counters carried on)
    load_loading_controller(f"sac:{back}")
    tr2 = OptionsTrainer(load_train_config(tiny(back, total_loadings=5, checkpoint_every=2)))
    assert tr2.restore() and tr2.counters["loadings"] == 4 and len(tr2.ma.buffer) == 0
    # never over an existing run
    import pytest
    with pytest.raises(FileExistsError):
        unpack(tmp_path / "model", back)


def test_a_small_demonstration_buffer_survives_the_export_and_comes_back(tmp_path, tiny):
    """An MPA's few scripted-rule loadings (its prior buffer) stay in resume.pt under keep_buffers_upto; the online
    buffers do not; a resumed trainer has the prior back and an empty online buffer."""
    from hrl import checkpoint as ckpt
    from hrl.export import unpack
    cfg = tiny(tmp_path / "run", total_loadings=10, checkpoint_every=20, high_level="mpa", train_mpa=True,
               mpa_prior_controller="fixed:1.5", mpa_prior_loadings=4, mpa_pretrain_updates=20)
    cfg["mpa"]["sac"].update(prior_fraction=0.5, prior_buffer_size=50, bc_weight=0.4)
    tr = OptionsTrainer(load_train_config(cfg))
    tr.train()
    assert len(tr.mpa.prior) == 4
    assert len(tr.mpa.buffer) == 6
    export(tmp_path / "run", tmp_path / "model", keep_buffers_upto=4)
    mpa = ckpt.load(tmp_path / "model" / "resume.pt")["agents"]["mpa"]
    assert mpa["prior"]["size"] == 4 and "buffer" not in mpa           # the 4 demonstrations kept, 6 online dropped
    assert "buffer" not in ckpt.load(tmp_path / "model" / "resume.pt")["agents"]["ma"]
    unpack(tmp_path / "model", tmp_path / "back")
    cfg2 = dict(cfg, out_dir=str(tmp_path / "back"), total_loadings=11)
    tr2 = OptionsTrainer(load_train_config(cfg2))
    assert tr2.restore()
    assert len(tr2.mpa.prior) == 4 and len(tr2.ma.buffer) == 0
    export(tmp_path / "run", tmp_path / "model0")                      # the default keeps none
    assert "prior" not in ckpt.load(tmp_path / "model0" / "resume.pt")["agents"]["mpa"]
