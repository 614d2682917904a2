"""The paper's reward terms as small pure functions named after its symbols.

Mucking Agent, every control step t (Backman et al., Eq. 2):

    r_t = w1 * C * W * r_p * r_l  -  w2 * p_w
    r_p = 1 - min(dx / 4 m, 1)^0.4        dx: lateral deviation of the bucket tip from the target
    r_l = l_t - l_{t-1}                    l: bucket fill fraction (mass / 17.5 t)
    C   = 0 on wall contact, else 1;  W = 0 if any wheel spins, else 1
    p_w = p_tilt + p_lift + p_steer + p_engine / 5      work [J] since the previous action

End-state bonus: r_T = 10 * r_p(T) * l_T.  Mucking Position Agent, once per loading:
r = l * s with s = exp(-d^2 / d0^2), d the longitudinal spread of the pile's edge, d0 = sqrt(2) m.
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from .config import RewardConfig


def r_p(dx: float, scale: float = 4.0, exponent: float = 0.4) -> float:
    """Position reward: 1 at the target, 0 at |dx| >= scale."""
    if not math.isfinite(dx):
        raise ValueError(f"r_p: lateral deviation must be finite, got {dx}")
    return 1.0 - min(abs(dx) / scale, 1.0) ** exponent


def r_l(l_t: float, l_prev: float) -> float:
    """Fill reward: the increment of the bucket fill fraction over the last step."""
    return float(l_t) - float(l_prev)


def C(wall_contact: bool) -> float:
    """Collision indicator: 0 while the vehicle touches a drift wall, else 1."""
    return 0.0 if wall_contact else 1.0


def W(wheel_spin: bool) -> float:
    """Traction indicator: 0 while any wheel spins, else 1."""
    return 0.0 if wheel_spin else 1.0


def p_w(p_tilt: float, p_lift: float, p_steer: float, p_engine: float, engine_divisor: float = 5.0) -> float:
    """Work [J] done since the previous action by the tilt, lift and steer cylinders and the engine/5."""
    for name, v in (("p_tilt", p_tilt), ("p_lift", p_lift), ("p_steer", p_steer), ("p_engine", p_engine)):
        if not math.isfinite(v):
            raise ValueError(f"p_w: '{name}' must be finite, got {v}")
    return float(p_tilt) + float(p_lift) + float(p_steer) + float(p_engine) / engine_divisor


def end_bonus(r_p_T: float, l_T: float, factor: float = 10.0) -> float:
    """Bonus on reaching the end state: factor * r_p(T) * l_T."""
    return factor * r_p_T * l_T


def s_planarity(d: float, d0: float = math.sqrt(2.0)) -> float:
    """MPA pile-shape term s = exp(-d^2 / d0^2)."""
    return math.exp(-(d * d) / (d0 * d0))


def mpa_reward(l: float, d: float, d0: float = math.sqrt(2.0)) -> float:
    """MPA reward r = l * s(d)."""
    return float(l) * s_planarity(d, d0)


def pile_edge_spread(heights: np.ndarray, x_coords: np.ndarray, threshold: float = 0.1,
                     y_mask: np.ndarray | None = None) -> float:
    """d: the longitudinal distance between the innermost and outermost points of the pile's edge.

    heights: (nx, ny) heightmap of the soil surface [m] over cells with centres x_coords (nx,)
    (x towards the face). For each lateral column the edge is the smallest x where the
    surface rises above `threshold`; columns without material (cleared to the floor) put
    their edge at the face (the innermost possible point). y_mask selects the columns that
    count (e.g. those inside the drift walls).
    """
    h = np.asarray(heights, dtype=float)
    x = np.asarray(x_coords, dtype=float)
    if h.ndim != 2 or h.shape[0] != x.shape[0]:
        raise ValueError(f"pile_edge_spread: heights {h.shape} must be (nx, ny) with nx = len(x_coords) = {x.shape[0]}")
    cols = np.arange(h.shape[1]) if y_mask is None else np.flatnonzero(y_mask)
    if cols.size == 0:
        return 0.0
    above = h[:, cols] > threshold
    first = np.where(above.any(axis=0), np.argmax(above, axis=0), h.shape[0] - 1)
    edge = x[first]
    return float(edge.max() - edge.min())


def ma_step_terms(cfg: RewardConfig, *, dx: float, l_t: float, l_prev: float, wall_contact: bool,
                  wheel_spin: bool, work: Mapping[str, float], end_state: bool) -> dict[str, float]:
    """All terms of the MA's reward for one control step, and their sum under "reward".

    The sum is exactly: reward = task + energy + bonus, with
    task = w1*C*W*r_p*r_l, energy = -w2*p_w (0 when the energy penalty is off), bonus = r_T or 0.
    """
    terms: dict[str, float] = {}
    terms["r_p"] = r_p(dx, cfg.position_scale, cfg.position_exponent)
    terms["r_l"] = r_l(l_t, l_prev)
    terms["C"] = C(wall_contact)
    terms["W"] = W(wheel_spin)
    terms["p_w"] = p_w(work["tilt"], work["lift"], work["steer"], work["engine"], cfg.engine_work_divisor)
    terms["reward_task"] = cfg.w1 * terms["C"] * terms["W"] * terms["r_p"] * terms["r_l"]
    terms["reward_energy"] = -cfg.w2 * terms["p_w"] if cfg.energy_penalty else 0.0
    terms["reward_bonus"] = end_bonus(terms["r_p"], l_t, cfg.end_bonus) if end_state else 0.0
    terms["reward"] = terms["reward_task"] + terms["reward_energy"] + terms["reward_bonus"]
    return terms
