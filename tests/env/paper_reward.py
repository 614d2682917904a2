"""The Mucking Agent's reward computed from the paper's equations (Backman et al., Eq. 2) with
the paper's constants, from what was measured, independently of lhd_taichi.rewards:

    r_t = 100 C W r_p r_l - 1e-6 p_w,  r_p = 1 - min(|dy| / 4 m, 1)^0.4,  r_l = l_t - l_{t-1},
    p_w = p_tilt + p_lift + p_steer + p_engine / 5,  end bonus r_T = 10 r_p(T) l_T.
"""
CAPACITY_KG = 17.5e3  # ST18 payload [paper]


def paper_reward(tip_y, target_y, mass_kg, mass_prev_kg, wall_contact, wheel_spin, work, end_state,
                 energy_penalty=True):
    dy = abs(tip_y - target_y)
    r_p = 1.0 - min(dy / 4.0, 1.0) ** 0.4
    l_t, l_prev = mass_kg / CAPACITY_KG, mass_prev_kg / CAPACITY_KG
    C = 0.0 if wall_contact else 1.0
    W = 0.0 if wheel_spin else 1.0
    p_w = work["tilt"] + work["lift"] + work["steer"] + work["engine"] / 5.0
    task = 100.0 * C * W * r_p * (l_t - l_prev)
    energy = -1e-6 * p_w if energy_penalty else 0.0
    bonus = 10.0 * r_p * l_t if end_state else 0.0
    return task + energy + bonus, task, energy, bonus


def check_step_reward(env, r, info, mass_prev_kg):
    """Assert the step's reward equals the paper's from the env's measurements; returns the
    loaded mass (the next step's previous mass)."""
    import pytest
    m = env.measurements()
    work = {k: info[f"work_{k}"] for k in ("tilt", "lift", "steer", "engine")}
    assert env.cfg.capacity == CAPACITY_KG
    exp, task, energy, bonus = paper_reward(m.bucket_tip[1], env.target_y, m.loaded_mass, mass_prev_kg,
                                            m.wall_contact, m.wheel_spin, work, info["end_state"],
                                            env.cfg.reward.energy_penalty)
    assert r == pytest.approx(exp, rel=1e-9, abs=1e-9), (r, exp, task, energy, bonus)
    assert info["reward_task"] == pytest.approx(task, rel=1e-9, abs=1e-12)
    return m.loaded_mass
