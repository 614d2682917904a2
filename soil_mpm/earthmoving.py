"""The fundamental earthmoving equation (Reece 1964; McKyes 1985) for a flat blade.

A blade of width w at depth d with rake angle beta (from the horizontal, in the direction of
travel), in soil of unit weight gamma = rho*g, friction angle phi, cohesion c, soil-tool
friction angle delta, adhesion c_a and surcharge q. For a planar rupture surface at angle
rho from the horizontal,

    F(rho) = w*d*[ gamma*d*(cot b + cot rho)/2 + c*(1 + cot rho*cot(rho+phi))
                   + c_a*(1 - cot b*cot(rho+phi)) + q*(cot b + cot rho) ]
             / [ cos(b+delta) + sin(b+delta)*cot(rho+phi) ]

and the soil's resistance is the minimum of F over rho (the failure plane that opens
first). The force on the blade acts at angle delta to the blade normal, so its horizontal and
vertical components are F_h = F*sin(b+delta), F_v = F*cos(b+delta) (F_v > 0 pushes the blade
down). For beta = 90 deg, delta = 0, c = 0 this is Coulomb's passive earth pressure
gamma*d^2/2 * tan^2(45 deg + phi/2) per unit width, which the tests check.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

G = 9.81


@dataclass(frozen=True)
class FEEResult:
    force_n: float            # total resisting force F [N]
    horizontal_force_n: float  # F*sin(beta+delta) [N]
    vertical_force_n: float    # F*cos(beta+delta) [N]
    rupture_angle_deg: float   # the minimising rho [deg]


def fee(width: float, depth: float, rake_deg: float, friction_deg: float, density: float,
        cohesion_pa: float = 0.0, tool_friction_deg: float = 0.0, adhesion_pa: float = 0.0,
        surcharge_pa: float = 0.0, g: float = G) -> FEEResult:
    """Minimum over the rupture angle of the fundamental earthmoving equation (SI units)."""
    for name, v in (("width", width), ("depth", depth), ("density", density)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"fee: '{name}' must be finite and > 0, got {v}")
    if not 0 < rake_deg < 180:
        raise ValueError(f"fee: 'rake_deg' must be in (0, 180), got {rake_deg}")
    if not 0 <= friction_deg < 90:
        raise ValueError(f"fee: 'friction_deg' must be in [0, 90), got {friction_deg}")
    b, phi, dl = (math.radians(x) for x in (rake_deg, friction_deg, tool_friction_deg))
    gamma = density * g
    rho = np.radians(np.linspace(0.5, 89.5, 17801))
    rho = rho[rho + phi < math.pi - 1e-6]
    cot = lambda x: 1.0 / np.tan(x)  # noqa: E731
    cb, cr, crp = 1.0 / math.tan(b), cot(rho), cot(rho + phi)
    num = (gamma * depth * (cb + cr) / 2 + cohesion_pa * (1 + cr * crp)
           + adhesion_pa * (1 - cb * crp) + surcharge_pa * (cb + cr))
    den = math.cos(b + dl) + math.sin(b + dl) * crp
    F = width * depth * num / den
    F = np.where(den > 0, F, np.inf)
    i = int(np.argmin(F))
    f = float(F[i])
    return FEEResult(f, f * math.sin(b + dl), f * math.cos(b + dl), float(np.degrees(rho[i])))


def passive_earth_pressure_coefficient(friction_deg: float) -> float:
    """Rankine/Coulomb K_p = tan^2(45 deg + phi/2) for a smooth vertical wall."""
    return math.tan(math.radians(45 + friction_deg / 2)) ** 2
