"""rsl-rl PPO (OnPolicyRunner) over the toy stand-in wrapped as an rsl-rl VecEnv: one iteration, resume, eval."""
from hrl.cli import eval_main
from hrl.config import load_train_config
from hrl.ppo import train_ppo
from hrl import checkpoint as ckpt


def _cfg(out, iters):
    return load_train_config("train_ppo", {
        "out_dir": str(out), "env": {"id": "hrl.testing:make_toy_env", "kwargs": {"max_steps": 20}},
        "ppo_iterations": iters,
        "ppo": {"num_steps_per_env": 8, "vec_env": {"num_envs": 2, "loadings_per_pile": 3},
                "actor": {"hidden_dims": [32, 32]}, "critic": {"hidden_dims": [32, 32]}}})


def test_ppo_iteration_resume_and_eval(tmp_path):
    out = tmp_path / "ppo"
    r = train_ppo(_cfg(out, 1))
    assert r["iterations"] == 1
    state = ckpt.load(out / "checkpoints" / "last.pt")
    assert state["iter"] == 1 and "actor_state_dict" in state and "optimizer_state_dict" in state
    r = train_ppo(_cfg(out, 2), resume=True)
    assert ckpt.load(out / "checkpoints" / "last.pt")["iter"] == 2
    rc = eval_main(["--env", "hrl.testing:make_toy_env", "--ma", f"ppo:{out}", "--positions", "fixed:0.0",
                    "--loadings", "2", "--out", str(tmp_path / "ev"), "--no-progress"])
    assert rc == 0 and (tmp_path / "ev" / "metrics.md").is_file()
