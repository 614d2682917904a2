"""Soil-study scenarios: the classic experiments a granular soil model must reproduce.

Each function builds its own small world with the package's solver (`MPMSolver`), runs it
and returns a dict of measured figures next to the reference value where one exists.
They are the public API behind the validation tests (`tests/soil/test_validation.py`) and
are meant for users' own soil studies too (vary the friction angle, cohesion, resolution).

Geometry. All scenarios are quasi-2D slabs (plane strain in x-z): the "drift" of each
world is a thin slot of thickness `thickness` (a few cells) with frictionless side walls,
which is the geometry of the experiments (Lube et al. 2005 channel collapses, Reece/McKyes
wide-blade cutting). The slot is a `DriftGeometry` like the real drift, so the same
boundary code (Coulomb floor, frictionless walls here, the end wall at x = length) is tested.
Material always starts stress-free and is brought to rest by the solver itself (with a
grid damping phase where stated); no stress state is prescribed.

Known numerical artefact (measured, see docs/soil_mpm.md): a cohesionless (c = 0) bed
settling from a stress-free lattice compacts by up to ~10 % in height within its first
0.25 s while the particles' J rises (particles at the Mohr-Coulomb apex carry no stress and
the grid cannot resolve their sub-cell packing); with the paper's c = 6 kPa it is ~3 %. The
scenarios therefore measure geometry after settling (e.g. `cut_depth_m` of the blade) rather
than assuming the initial one.

Units SI; `preset` picks the resolution of `configs/soil.yaml` ("train" 0.32 m, "fidelity"
0.1 m) unless `dx` is given explicitly.
"""
from __future__ import annotations

import functools
import math
import threading
from typing import Any

import numpy as np

from lhd_common.drift import DriftGeometry
from lhd_common.geometry import BoxPart, ToolGeometry

from . import pool
from .config import load_soil_config
from .earthmoving import fee
from .solver import MPMSolver

G = 9.81


# ------------------------------------------------------------------------- helpers
_borrowed = threading.local()


def _held() -> list:
    """This thread's solvers borrowed by the running scenarios (innermost last)."""
    return _borrowed.__dict__.setdefault("solvers", [])


def _gives_back_its_solvers(fn):
    """The scenario's solvers are borrowed from soil_mpm.pool (a second study of the same shape in this
    process compiles nothing) and given back when it returns or raises."""
    @functools.wraps(fn)
    def run(*args, **kw):
        held = _held()
        depth = len(held)
        try:
            return fn(*args, **kw)
        finally:
            while len(held) > depth:
                pool.give_back(held.pop())
    return run


def _slab_world(length: float, height: float, thickness: float, dx: float | None, preset: str,
                friction_deg: float, cohesion_pa: float, density: float, floor_friction: float,
                max_particles: int, x_min: float = 0.0, sleep: bool = False,
                material: dict | None = None, tool: dict | None = None,
                resolution: dict | None = None) -> MPMSolver:
    """A quasi-2D slot `thickness` wide (y), `length` long (x, end wall at x = length, open
    end at x_min), `height` tall, with frictionless side walls and a Coulomb floor."""
    rise = min(0.02, 0.25 * thickness)  # the DriftGeometry's roof arc; kept tiny and above the soil
    drift = DriftGeometry(width=thickness, height=height, wall_height=height - rise, length=length,
                          pile_depth=0.5 * length, floor_friction=floor_friction, wall_friction=0.0)
    mat = {"friction_angle_deg": float(friction_deg), "cohesion": float(cohesion_pa), "density": float(density),
           "density_spread": 0.0}
    mat.update(material or {})
    over: dict[str, Any] = {"material": mat, "domain": {"x_min": float(x_min)}, "sleep": {"enabled": bool(sleep)}}
    over["resolution"] = dict(resolution or {})
    if dx is not None:
        over["resolution"]["dx"] = float(dx)
    if tool:
        over["tool"] = tool
    cfg = load_soil_config(preset=preset, overrides=over)
    # MPMSolver is looked up here at call time: the `lhd soil` CLI swaps in a subclass that tracks progress
    solver = pool.borrow(1, max_particles, cfg, drift, cls=MPMSolver)
    _held().append(solver)
    return solver


def _lattice(solver: MPMSolver, lo, hi) -> np.ndarray:
    """Particle positions filling the box [lo, hi] on the solver's own particle lattice."""
    return solver.lattice_points(lo, hi)


def _surface_profile(x: np.ndarray, z: np.ndarray, bins: np.ndarray, top: float) -> np.ndarray:
    """Surface height per x bin: the highest particle top (z + half spacing); 0 where empty."""
    idx = np.digitize(x, bins) - 1
    h = np.zeros(len(bins) - 1)
    ok = (idx >= 0) & (idx < len(h))
    np.maximum.at(h, idx[ok], z[ok] + top)
    return h


def _deposit(solver: MPMSolver, length: float, s: float):
    """A settled deposit against the end wall: its front x (0.2 % quantile of particle x, so a
    few stray grains do not count), final height (99.8 % quantile of z), the surface profile
    per cell-wide x bin and the flank angle (a line fitted between 20 % and 80 % of the height)."""
    d = solver.export(0)
    px, pz = d["x"][:, 0], d["x"][:, 2]
    half = 0.5 * solver.p_spacing
    front = float(np.quantile(px, 0.002)) - half[0]
    H_inf = float(np.quantile(pz, 0.998)) + half[2]
    bins = np.arange(front, length + 1e-9, s)
    prof = _surface_profile(px, pz, bins, half[2])
    xc = 0.5 * (bins[:-1] + bins[1:])
    sel = (prof > 0.2 * H_inf) & (prof < 0.8 * H_inf)
    angle = float(np.degrees(np.arctan(abs(np.polyfit(xc[sel], prof[sel], 1)[0])))) if sel.sum() >= 2 else float("nan")
    return front, H_inf, xc, prof, angle


def _settle(solver: MPMSolver, t_max: float, chunk: float = 0.1, ke_tol: float = 1e-6,
            damping: float = 0.0, t_min: float = 0.0) -> float:
    """Step until the kinetic energy per unit potential scale falls below ke_tol (or t_max)."""
    m = solver.total_mass(0)
    scale = m * G * 1.0
    t = 0.0
    while t < t_max:
        solver.step(chunk, damping=damping)
        t += chunk
        if t >= t_min and solver.kinetic_energy(0) < ke_tol * scale:
            break
    return t


# ------------------------------------------------------------------------- hydrostatic
@_gives_back_its_solvers
def hydrostatic(height: float = 2.0, preset: str = "fidelity", dx: float | None = None,
                friction_deg: float = 50.0, cohesion_pa: float = 6000.0, density: float = 2700.0,
                length_factor: float = 4.0, t_settle: float = 4.0) -> dict:
    """Geostatic layer: a layer `height` deep and `length_factor`*height long against the
    frictionless end wall, settled under gravity from a stress-free start (a damped phase of
    1.5 s, then undamped to `t_settle`). In a laterally uniform layer the vertical stress at
    height z equals g times the mass above z per unit area, whatever the lateral stress
    ratio. It is checked within one layer height of the end wall (away from the free edge at
    the other end), one grid-cell layer at a time: the mean vertical Cauchy stress of the
    particles in the layer against g * (mass of the particles above the layer's mean height)
    / area, i.e. rho*g*z with the density and depth the solver actually has. The top two and
    bottom two cell layers are excluded (the free surface, where depth -> 0, and the floor's
    boundary-condition band).

    Returns `max_rel_error` over the checked layers, `mean_rel_error`, the profile
    (`height_m`, `sigma_zz_pa`, `expected_pa`), `particle_scatter` (the std of single
    particles' sigma_zz around their layer's mean, relative to it: MPM's momentum balance
    constrains the layer mean, not each of the 8 particles of a cell) and the settled `mass_kg`.
    """
    s = _probe_dx(preset, dx)
    th = 2 * s
    length = length_factor * height + 4 * s
    solver = _slab_world(length, height + 4 * s, th, dx, preset, friction_deg, cohesion_pa, density,
                         floor_friction=0.8, max_particles=_cap(length, height, th, s))
    x = _lattice(solver, (length - length_factor * height, -th / 2, 0.0), (length, th / 2, height))
    solver.set_particles(0, x)
    t = 0.0
    while t < t_settle - 1e-9:
        solver.step(0.1, damping=5.0 if t < 1.5 else 0.0)
        t += 0.1
    d = solver.export(0)
    x, z, szz = d["x"][:, 0], d["x"][:, 2], -d["stress"][:, 2, 2]
    near = x > length - height
    area = height * th
    pm = solver.particle_mass(0)
    zn, sn = np.sort(z[near]), szz[near]
    layer = np.floor((z[near] - solver.origin[2]) / s + 1e-6).astype(int)
    ks = np.unique(layer)
    heights, sig, exp, scatter = [], [], [], []
    for k in ks[2:-2]:
        sel = layer == k
        if sel.sum() < 8:
            continue
        zc = float(np.mean(z[near][sel]))
        m_above = pm * (len(zn) - np.searchsorted(zn, zc, side="right"))
        heights.append(zc)
        sig.append(float(np.mean(sn[sel])))
        exp.append(G * m_above / area)
        scatter.append(float(np.std(sn[sel]) / max(abs(np.mean(sn[sel])), 1e-9)))
    heights, sig, exp = map(np.asarray, (heights, sig, exp))
    err = np.abs(sig - exp) / exp
    return {"max_rel_error": float(err.max()), "mean_rel_error": float(err.mean()), "height_m": heights,
            "sigma_zz_pa": sig, "expected_pa": exp, "particle_scatter": float(np.mean(scatter)),
            "mass_kg": solver.total_mass(0), "settle_time_s": t, "dx": solver.dx}


# ------------------------------------------------------------------------- column collapse
@_gives_back_its_solvers
def column_collapse(aspect_ratio: float, friction_deg: float, cohesion_pa: float = 0.0,
                    preset: str = "fidelity", dx: float | None = None, base_length: float = 1.0,
                    density: float = 2000.0, floor_friction: float = 0.8, t_max: float = 6.0,
                    damping: float = 0.0, ke_tol: float = 1e-7) -> dict:
    """Granular column collapse in a quasi-2D channel (Lube et al. 2005; Lajeunesse 2005;
    Balmforth & Kerswell 2005). A column L0 = `base_length` long and H0 = a*L0 tall stands
    against the end wall (x = length) and is released on a rough floor at t = 0; it spreads
    towards -x until at rest. Measured: the runout L_inf (from the wall to the deposit's front,
    the 0.2 % quantile of particle x, so a few stray grains do not count), the final height
    H_inf (the 99.8 % quantile of z) and the deposit's flank angle (a line fitted to the surface
    profile between 20 % and 80 % of H_inf).

    Returns `runout_ratio` = (L_inf - L0)/L0, `final_height_ratio` = H_inf/H0,
    `deposit_angle_deg` and the quasi-2D reference `reference_runout_ratio` (1.2*a for a < 2.5,
    1.2*2.5^(1/3)*a^(2/3) above, continuous at a = 2.5). `damping` (1/s, grid damping) is
    zero for the collapse itself; `repose` uses it to make the slump quasi-static.
    """
    a = float(aspect_ratio)
    if not (math.isfinite(a) and 0 < a <= 10):
        raise ValueError(f"column_collapse: aspect_ratio must be in (0, 10], got {aspect_ratio}")
    s = _probe_dx(preset, dx)
    L0, H0 = float(base_length), a * float(base_length)
    ref = 1.2 * a if a < 2.5 else 1.2 * 2.5 ** (1 / 3) * a ** (2 / 3)
    length = L0 * (1.0 + 2.0 * ref + 1.0) + 6 * s  # room for twice the expected runout
    th = 2 * s
    solver = _slab_world(length, H0 + 4 * s, th, dx, preset, friction_deg, cohesion_pa, density,
                         floor_friction=floor_friction, max_particles=_cap(L0, H0, th, s))
    x = _lattice(solver, (length - L0, -th / 2, 0.0), (length, th / 2, H0))
    solver.set_particles(0, x)
    t = _settle(solver, t_max, chunk=0.1, ke_tol=ke_tol, damping=damping, t_min=1.0)
    front, H_inf, xc, prof, angle = _deposit(solver, length, s)
    L_inf = length - front
    return {"runout_ratio": (L_inf - L0) / L0, "final_height_ratio": H_inf / H0, "deposit_angle_deg": angle,
            "reference_runout_ratio": ref, "runout_m": L_inf, "time_s": t, "dx": solver.dx,
            "mass_conserved": bool(solver.total_mass(0) == len(x) * solver.particle_mass(0)),
            "profile_x_m": xc, "profile_z_m": prof}


# ------------------------------------------------------------------------- angle of repose
@_gives_back_its_solvers
def repose(friction_deg: float, cohesion_pa: float = 0.0, preset: str = "fidelity", dx: float | None = None,
           height: float = 1.0, density: float = 2000.0, damping: float = 10.0, t_max: float = 8.0) -> dict:
    """Angle of repose from a slow dam break (quasi-2D): a block `height` tall and `height`
    long stands against the end wall with its free face vertical and is released on a rough
    floor under strong grid damping (`damping` 1/s, so the slump is quasi-static and inertia
    does not carry material past the static limit). It slumps until the slope is statically
    stable. The repose angle is that of the deposit's flank: a line fitted to the surface
    profile between 20 % and 80 % of the final height. For a cohesionless Mohr-Coulomb soil
    an infinite slope is stable up to phi, so the angle must come out at or just below phi
    (numerical dissipation lowers it a little); cohesion lets the slope stand steeper.
    The damping is a settling device here (it breaks momentum conservation), named so.
    """
    r = column_collapse(1.0, friction_deg, cohesion_pa, preset=preset, dx=dx, base_length=height,
                        density=density, t_max=t_max, damping=damping, ke_tol=1e-8)
    return {"angle_deg": r["deposit_angle_deg"], "friction_deg": float(friction_deg),
            "final_height_ratio": r["final_height_ratio"], "runout_ratio": r["runout_ratio"], "dx": r["dx"],
            "time_s": r["time_s"], "profile_x_m": r["profile_x_m"], "profile_z_m": r["profile_z_m"]}


# ------------------------------------------------------------------------- blade cutting
@_gives_back_its_solvers
def blade_cutting(width: float, depth: float, rake_deg: float, friction_deg: float, cohesion_pa: float = 0.0,
                  speed: float = 0.4, preset: str = "fidelity", dx: float | None = None, density: float = 2000.0,
                  tool_friction: float = 0.3, travel: float | None = None, bed_depth: float | None = None,
                  cfl: float | None = None) -> dict:
    """A flat blade of width `width` cutting `depth` deep through a level bed at `speed`
    (quasi-static: slow enough that inertia, rho*v^2*depth, is a few % of the weight term).

    Quasi-2D: the slot is 2 cells wide with frictionless walls and the blade spans it; forces
    are scaled by width/slot thickness (plane strain, the FEE's setting). The blade is a plate
    at rake angle beta from the horizontal (its face towards the travel direction +x, top
    leaning back), its tip `depth` below the bed surface. It starts embedded (the bed above
    the cut only ahead of its face), the bed settles against it, then it travels `travel`
    (default 2*depth); the steady forces are the means over the second half of the travel,
    after the first failure wedge has formed (the full history is returned). `cfl` overrides the
    preset's CFL number (the substep study, docs/soil_mpm.md). The plate's end
    below its tip is bevelled off horizontally: a sharp cutting edge, as the FEE's blade (a
    blunt end face of a raked plate pushes forward and down into the bed under the cut: 18 %
    more force at 60 deg, measured).

    The cut soil does not leave: it rides up the blade and heaps over the failure wedge, and
    the force grows with travel (at 60 deg rake it doubles over the travel). The FEE counts
    that heap as a surcharge q on the wedge's top surface (from the blade face at the bed
    surface to the rupture plane's exit); q is measured after every step as the weight of the
    particles above the bed surface over that stretch, and the FEE with the steady window's
    mean q is the reference (`fee_surcharged_*`; McKyes 1985, the q term). Soil-tool friction
    delta = atan(tool_friction). The FEE is evaluated at the settled cut depth (`cut_depth_m`).

    Returns `horizontal_force_n` (resisting travel), `vertical_force_n` (downwards positive),
    `fee_horizontal_force_n`, `fee_vertical_force_n` (the earthmoving equation for the same
    case, no adhesion, no surcharge), `fee_surcharged_horizontal_force_n`,
    `fee_surcharged_vertical_force_n` and `surcharge_pa` (with the measured heap),
    the force and surcharge histories.
    """
    for name, v in (("width", width), ("depth", depth), ("speed", speed)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"blade_cutting: '{name}' must be finite and > 0, got {v}")
    if not 20.0 <= rake_deg <= 90.0:
        raise ValueError(f"blade_cutting: rake_deg must be in [20, 90], got {rake_deg}")
    s = _probe_dx(preset, dx)
    travel = 2.0 * depth if travel is None else float(travel)
    D = max(2.5 * depth, depth + 4 * s) if bed_depth is None else float(bed_depth)
    beta = math.radians(rake_deg)
    th = 2 * s
    # The blade starts embedded: the layer below the cut runs under and behind it, the layer
    # above the cut only ahead of its face. Behind the blade the lower layer ends in a slope
    # that starts inside the domain (x >= x0).
    h_low = D - depth
    x_blade = 3.0 * h_low + 8 * s
    ahead = 4.0 * depth + travel + 4 * s       # room for the failure wedge at the end of travel
    length = x_blade + ahead
    x0 = 2 * s
    solver = _slab_world(length, D + 3 * depth + 4 * s, th, dx, preset, friction_deg, cohesion_pa, density,
                         floor_friction=0.8, max_particles=_cap(length, D, th, s),
                         tool={"friction": float(tool_friction), "penetration_force_scaling": 1.0},
                         resolution=None if cfl is None else {"cfl": float(cfl)})
    # the soil sees the tool surface offset by the contact margin: put the effective tip at depth d
    tip0 = np.array([x_blade, 0.0, h_low + solver.tool_margin])
    u = np.array([-math.cos(beta), 0.0, math.sin(beta)])   # along the blade, tip -> top (up and back)
    n = np.array([math.sin(beta), 0.0, math.cos(beta)])    # face normal, towards the soil ahead
    # behind the blade the lower layer ends in a slope at 30 deg (< phi): a vertical end face slumped for most
    # of the settling time (2.3 of 2.6 s at 60 deg rake) and cost more than the cut itself
    slope = math.radians(30.0)
    xs = x0 + 3.0 * h_low - h_low / math.tan(slope)
    x = _lattice(solver, (xs, -th / 2, 0.0), (length, th / 2, D))
    keep = ((x[:, 2] <= h_low) & (x[:, 2] <= (x[:, 0] - xs) * math.tan(slope))) | ((x - tip0) @ n >= 0.5 * s)
    solver.set_particles(0, x[keep])
    L_b = (D - h_low + 2.5 * depth) / math.sin(beta)       # reaches well above the surface
    tb = 0.5 * s
    center_local = 0.5 * L_b * u - 0.5 * tb * n            # the face plane passes through the tip
    Rm = np.column_stack([u, [0.0, -1.0, 0.0], n])         # part axes: x -> u, y -> -y, z -> n (right-handed)
    # the plate's end below the tip is bevelled off by the horizontal plane through the tip: a
    # sharp cutting edge (the FEE's blade) instead of a blunt end face pushing forward-down
    nc = Rm.T @ np.array([0.0, 0.0, -1.0])
    part = BoxPart(center=tuple(center_local), half_extents=(0.5 * L_b, 0.5 * th + s, 0.5 * tb),
                   quat=_quat_from_matrix(Rm), name="blade",
                   clip=(*map(float, nc), float(center_local[2])))
    solver.set_tool_geometry(ToolGeometry(parts=(part,)))
    ident = (0.0, 0.0, 0.0, 1.0)
    solver.set_tool_state(tip0, ident, np.zeros(3), np.zeros(3), env=0)
    _settle(solver, 3.0, damping=5.0, t_min=0.8)
    _settle(solver, 0.6, t_min=0.3)
    dd = solver.export(0)
    ahead_sel = dd["x"][:, 0] > x_blade + 2 * depth
    surf = float(np.quantile(dd["x"][ahead_sel, 2], 0.999)) + 0.5 * solver.p_spacing[2]
    depth_eff = surf - (tip0[2] - solver.tool_margin)
    v = np.array([speed, 0.0, 0.0])
    chunk = 0.05
    steps = int(math.ceil(travel / speed / chunk))
    delta_deg = math.degrees(math.atan(tool_friction))
    ref0 = fee(width, depth_eff, rake_deg, friction_deg, density, cohesion_pa=cohesion_pa, tool_friction_deg=delta_deg)
    # the wedge's top surface: from the blade face at the bed surface to the rupture plane's exit
    top_back = depth_eff / math.tan(beta)
    top_front = depth_eff / math.tan(math.radians(ref0.rupture_angle_deg))
    pm = solver.particle_mass(0)
    hist_x, hist_f, hist_q = [], [], []
    for k in range(steps):
        solver.set_tool_state(tip0 + v * (k * chunk), ident, v, np.zeros(3), env=0)
        r = solver.step(chunk)
        hist_x.append((k + 0.5) * chunk * speed)
        hist_f.append(r.force[0].copy())
        # surcharge: the weight of the soil heaped above the bed surface over the wedge's top
        # (the cut soil rides up the blade and heaps ahead of it; the FEE's q)
        xt = tip0[0] + speed * (k + 1) * chunk
        xp = solver.positions(0)
        over = (xp[:, 2] > surf) & (xp[:, 0] > xt - top_back - 0.5 * s) & (xp[:, 0] < xt + top_front)
        hist_q.append(float(over.sum()) * pm * G / (th * (top_back + top_front)))
    hist_x, hist_f, hist_q = np.asarray(hist_x), np.asarray(hist_f), np.asarray(hist_q)
    scale = width / th
    steady = hist_x > 0.5 * travel
    fh = float(-hist_f[steady, 0].mean() * scale)
    fv = float(-hist_f[steady, 2].mean() * scale)
    q = float(hist_q[steady].mean())
    ref_q = fee(width, depth_eff, rake_deg, friction_deg, density, cohesion_pa=cohesion_pa,
                tool_friction_deg=delta_deg, surcharge_pa=q)
    ref = ref0
    return {"horizontal_force_n": fh, "vertical_force_n": fv, "fee_horizontal_force_n": ref.horizontal_force_n,
            "fee_vertical_force_n": ref.vertical_force_n, "ratio_horizontal": fh / ref.horizontal_force_n,
            "surcharge_pa": q, "fee_surcharged_horizontal_force_n": ref_q.horizontal_force_n,
            "fee_surcharged_vertical_force_n": ref_q.vertical_force_n,
            "ratio_horizontal_surcharged": fh / ref_q.horizontal_force_n, "surcharge_history_pa": hist_q,
            "cut_depth_m": depth_eff, "travel_m": hist_x, "force_history_n": -hist_f * scale, "dx": solver.dx,
            "inertia_fraction": density * speed ** 2 * depth * width / max(ref.horizontal_force_n, 1e-9)}


# ------------------------------------------------------------------------- internals
def _probe_dx(preset: str, dx: float | None) -> float:
    if dx is not None:
        if not (math.isfinite(dx) and dx > 0):
            raise ValueError(f"dx must be finite and > 0, got {dx}")
        return float(dx)
    return float(load_soil_config(preset=preset).resolution.dx)


def _cap(length: float, height: float, thickness: float, s: float) -> int:
    """Particle capacity for a block (with generous slack), ppc up to 2^3."""
    cells = (length / s + 2) * (height / s + 2) * (thickness / s + 2)
    return int(cells * 8 * 1.2) + 1000


def _quat_from_matrix(R: np.ndarray) -> tuple:
    from scipy.spatial.transform import Rotation
    return tuple(Rotation.from_matrix(R).as_quat())
