"""`lhd soil STUDY`: the soil-study scenarios of `soil_mpm.scenarios` from the command line.

    lhd soil collapse    [--aspect A] [--base-length M]            granular column collapse (runout)
    lhd soil repose      [--height M]                              angle of repose (slow dam break)
    lhd soil blade       [--width M] [--depth M] [--rake DEG] [--speed M/S] [--tool-friction MU]
                                                                   cutting force against the FEE
    lhd soil hydrostatic [--height M]                              geostatic stress against rho*g*z

Common options: `--preset train|fidelity` (resolution of configs/soil.yaml; fidelity = 0.1 m),
`--dx M` (overrides the preset), `--friction DEG`, `--cohesion PA`, `--density KG/M3`,
`--out DIR` (default out/soil/STUDY), `--no-render`.

Each run prints the measured figures beside their reference value and writes to `--out`:
`summary.json` (parameters, figures, reference, pass/fail of the reference's tolerance, wall
time), `profile.png` / `force.png` / `stress.png` (matplotlib), `particles.png` (the final
particles, side view, coloured by pressure) and `particles.ply` (the final state as a binary
PLY: positions, colours, velocity, stress; opens in Open3D, MeshLab, CloudCompare).
A tqdm bar shows the simulated time. docs/soil_studies.md walks through one study.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

STUDIES = ("collapse", "repose", "blade", "hydrostatic")
# scenario defaults where the user gives none (the validation tests' settings; soil_validation.md)
DEFAULTS = {
    "collapse": {"friction": 30.0, "cohesion": 0.0, "density": 2000.0},
    "repose": {"friction": 30.0, "cohesion": 0.0, "density": 2000.0},
    "blade": {"friction": 35.0, "cohesion": 0.0, "density": 2000.0},
    "hydrostatic": {"friction": 50.0, "cohesion": 6000.0, "density": 2700.0},
}


class StudyError(ValueError):
    """A parameter out of range (the message names it)."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="lhd soil", description="Run a soil-study scenario and compare it with its "
                                "reference value (plots, summary JSON, rendering).")
    p.add_argument("study", choices=STUDIES)
    p.add_argument("--preset", default="fidelity", help="resolution preset of configs/soil.yaml (default fidelity)")
    p.add_argument("--dx", type=float, help="grid spacing [m] (overrides the preset)")
    p.add_argument("--friction", type=float, help="friction angle [deg]")
    p.add_argument("--cohesion", type=float, help="cohesion [Pa]")
    p.add_argument("--density", type=float, help="density [kg/m^3]")
    p.add_argument("--out", help="output directory (default out/soil/STUDY)")
    p.add_argument("--no-render", action="store_true", help="skip particles.png / particles.ply")
    p.add_argument("--no-progress", action="store_true")
    g = p.add_argument_group("collapse")
    g.add_argument("--aspect", type=float, default=1.0, help="column aspect ratio H0/L0 (collapse)")
    g.add_argument("--base-length", type=float, default=1.0, help="column length L0 [m] (collapse)")
    g = p.add_argument_group("repose / hydrostatic")
    g.add_argument("--height", type=float, help="block height [m] (repose: 1.0, hydrostatic: 2.0)")
    g = p.add_argument_group("blade")
    g.add_argument("--width", type=float, default=1.0, help="blade width [m]")
    g.add_argument("--depth", type=float, default=0.3, help="cut depth [m]")
    g.add_argument("--rake", type=float, default=90.0, help="rake angle from the horizontal [deg], 20..90")
    g.add_argument("--speed", type=float, default=0.3, help="blade speed [m/s]")
    g.add_argument("--tool-friction", type=float, default=0.3, help="soil-tool friction coefficient")
    g = p.add_argument_group("time")
    g.add_argument("--t-max", type=float, help="simulated time limit [s] (collapse/repose: 6/8, hydrostatic: 4)")
    return p


def _check(a) -> None:
    """Range checks, each naming the option."""
    def need(ok, msg):
        if not ok:
            raise StudyError(msg)

    def finite(name, v):
        need(v is None or math.isfinite(v), f"--{name} must be a finite number, got {v}")

    for name in ("dx", "friction", "cohesion", "density", "aspect", "base_length", "height", "width", "depth",
                 "rake", "speed", "tool_friction", "t_max"):
        finite(name.replace("_", "-"), getattr(a, name))
    need(a.dx is None or 0.005 <= a.dx <= 1.0, f"--dx must be in [0.005, 1] m, got {a.dx}")
    need(0.0 < a.friction < 90.0, f"--friction must be in (0, 90) degrees, got {a.friction}")
    need(0.0 <= a.cohesion <= 1e7, f"--cohesion must be in [0, 1e7] Pa, got {a.cohesion}")
    need(100.0 <= a.density <= 20000.0, f"--density must be in [100, 20000] kg/m^3, got {a.density}")
    need(0.0 < a.aspect <= 10.0, f"--aspect must be in (0, 10], got {a.aspect}")
    need(0.0 < a.base_length <= 20.0, f"--base-length must be in (0, 20] m, got {a.base_length}")
    need(a.height is None or 0.0 < a.height <= 20.0, f"--height must be in (0, 20] m, got {a.height}")
    need(0.0 < a.width <= 20.0, f"--width must be in (0, 20] m, got {a.width}")
    need(0.0 < a.depth <= 5.0, f"--depth must be in (0, 5] m, got {a.depth}")
    need(20.0 <= a.rake <= 90.0, f"--rake must be in [20, 90] degrees, got {a.rake}")
    need(0.0 < a.speed <= 5.0, f"--speed must be in (0, 5] m/s, got {a.speed}")
    need(0.0 <= a.tool_friction <= 2.0, f"--tool-friction must be in [0, 2], got {a.tool_friction}")
    need(a.t_max is None or 0.0 < a.t_max <= 600.0, f"--t-max must be in (0, 600] s, got {a.t_max}")
    dx = a.dx
    if dx is None:
        from .config import load_soil_config
        try:
            dx = load_soil_config(preset=a.preset).resolution.dx
        except Exception as e:  # unknown preset: the config's own message names it
            raise StudyError(f"--preset: {e}") from e
    size = {"collapse": a.base_length * min(a.aspect, 1.0), "repose": a.height or 1.0,
            "hydrostatic": a.height or 2.0, "blade": a.depth}[a.study]
    need(size >= 2.0 * dx, f"the {a.study} study is {size:g} m across its smallest side but --dx is {dx:g} m: "
         f"give a smaller --dx or a larger body (at least 2 cells)")
    cells = {"collapse": a.base_length * (a.aspect + 1.0) * (2.4 * a.aspect + 2.0) / dx ** 2,
             "repose": 4.4 * (a.height or 1.0) ** 2 / dx ** 2, "hydrostatic": 4.0 * (a.height or 2.0) ** 2 / dx ** 2,
             "blade": 20.0 * a.depth ** 2 / dx ** 2}[a.study]
    need(cells <= 2e6, f"--dx {dx:g} m gives about {cells:.2g} cells in the slab (limit 2e6): give a larger --dx")


class _Tracker:
    """Counts simulated time on a tqdm bar and keeps the solver for the rendering (the scenarios build or
    borrow their own solver and do not return it; the rendering reads it after the study has given it back to
    soil_mpm.pool, which changes nothing until the next borrow)."""

    active: "_Tracker | None" = None

    def __init__(self, total_s: float, enabled: bool):
        self.total_s, self.enabled, self.solver, self.bar = total_s, enabled, None, None

    def __enter__(self):
        from tqdm import tqdm

        from . import scenarios
        self._mod, self._orig = scenarios, scenarios.MPMSolver
        self.bar = tqdm(total=round(self.total_s, 2), desc="simulated", unit="s", file=sys.stderr,
                        disable=not self.enabled, bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s [{elapsed}<{remaining}]")
        # one tracked class per process, so that a second study of the same shape borrows the first one's solver
        scenarios.MPMSolver = _tracked_class(self._orig)
        _Tracker.active = self
        return self

    def step(self, solver, duration: float) -> None:
        self.solver = solver
        self.bar.update(min(float(duration), max(self.bar.total - self.bar.n, 0.0)))

    def __exit__(self, *exc):
        self._mod.MPMSolver = self._orig
        _Tracker.active = None
        self.bar.close()
        return False


_TRACKED: dict[type, type] = {}


def _tracked_class(base: type) -> type:
    if base not in _TRACKED:
        class Tracked(base):
            def step(self, duration, *args, **kw):
                r = super().step(duration, *args, **kw)
                if _Tracker.active is not None:
                    _Tracker.active.step(self, duration)
                return r
        _TRACKED[base] = Tracked
    return _TRACKED[base]


def _run(a):
    from . import scenarios
    h = a.height
    if a.study == "collapse":
        t_max = a.t_max or 6.0
        kw = dict(aspect_ratio=a.aspect, friction_deg=a.friction, cohesion_pa=a.cohesion, preset=a.preset, dx=a.dx,
                  base_length=a.base_length, density=a.density, t_max=t_max)
        return t_max, lambda: scenarios.column_collapse(**kw), kw
    if a.study == "repose":
        t_max = a.t_max or 8.0
        kw = dict(friction_deg=a.friction, cohesion_pa=a.cohesion, preset=a.preset, dx=a.dx, height=h or 1.0,
                  density=a.density, t_max=t_max)
        return t_max, lambda: scenarios.repose(**kw), kw
    if a.study == "hydrostatic":
        t_max = a.t_max or 4.0
        kw = dict(height=h or 2.0, preset=a.preset, dx=a.dx, friction_deg=a.friction, cohesion_pa=a.cohesion,
                  density=a.density, t_settle=t_max)
        return t_max, lambda: scenarios.hydrostatic(**kw), kw
    kw = dict(width=a.width, depth=a.depth, rake_deg=a.rake, friction_deg=a.friction, cohesion_pa=a.cohesion,
              speed=a.speed, preset=a.preset, dx=a.dx, density=a.density, tool_friction=a.tool_friction)
    return 3.6 + 2.0 * a.depth / a.speed, lambda: scenarios.blade_cutting(**kw), kw


def figures(study: str, r: dict) -> list[tuple[str, float, float | None, str, bool | None]]:
    """(name, measured, reference, criterion, ok) rows for the study's result dict."""
    if study == "collapse":
        ref = r["reference_runout_ratio"]
        return [("runout ratio (L_inf-L0)/L0", r["runout_ratio"], ref, "within 35 % (Lube et al. 2005, quasi-2D)",
                 abs(r["runout_ratio"] - ref) <= 0.35 * ref),
                ("final height ratio H_inf/H0", r["final_height_ratio"], None, "< 1", r["final_height_ratio"] < 1.0),
                ("deposit angle [deg]", r["deposit_angle_deg"], None, "", None)]
    if study == "repose":
        phi = r["friction_deg"]
        ang = r["angle_deg"]
        return [("repose angle [deg]", ang, phi, "phi-7 <= angle <= phi+1 (c = 0)",
                 bool(math.isfinite(ang) and phi - 7.0 <= ang <= phi + 1.0) if r.get("cohesion_pa", 0.0) == 0 else None)]
    if study == "blade":
        rq = r["ratio_horizontal_surcharged"]
        return [("horizontal force [N]", r["horizontal_force_n"], r["fee_surcharged_horizontal_force_n"],
                 "within a factor 1.5 of the FEE with the measured heap as surcharge (Reece 1964; McKyes 1985)",
                 1 / 1.5 <= rq <= 1.5),
                ("vertical force [N] (down +)", r["vertical_force_n"], r["fee_surcharged_vertical_force_n"], "", None),
                ("horizontal force, FEE without surcharge [N]", r["horizontal_force_n"], r["fee_horizontal_force_n"], "", None),
                ("surcharge of the heaped soil [Pa]", r["surcharge_pa"], None, "", None),
                ("cut depth after settling [m]", r["cut_depth_m"], None, "", None),
                ("inertia fraction", r["inertia_fraction"], None, "< 0.1 (quasi-static)", r["inertia_fraction"] < 0.1)]
    return [("max rel. error of sigma_zz", r["max_rel_error"], 0.0, "< 5 % (rho*g*z)", r["max_rel_error"] < 0.05),
            ("mean rel. error of sigma_zz", r["mean_rel_error"], 0.0, "", None),
            ("particle scatter", r["particle_scatter"], None, "", None)]


def _plots(study: str, r: dict, kw: dict, out: Path) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    written = []
    if study in ("collapse", "repose"):
        fig, ax = plt.subplots(figsize=(7, 3.2), dpi=110)
        x, z = np.asarray(r["profile_x_m"]), np.asarray(r["profile_z_m"])
        ax.fill_between(x, 0, z, step="mid", color="#b08a5a", alpha=0.8, label="deposit (final)")
        L0 = kw.get("base_length", kw.get("height", 1.0))
        H0 = L0 * kw.get("aspect_ratio", 1.0)
        ds = float(x[1] - x[0]) if len(x) > 1 else 0.0
        wall = float(x[0] - 0.5 * ds) + L0 * (1.0 + r["runout_ratio"])  # the profile starts at the front
        ax.plot([wall - L0, wall - L0, wall], [0, H0, H0], "k--", lw=1, label="initial column")
        if study == "collapse":
            ref = r["reference_runout_ratio"]
            ax.axvline(wall - L0 * (1 + ref), color="tab:red", lw=1, label=f"reference runout (1.2a law)")
        else:
            phi = math.radians(r["friction_deg"])
            top = float(z.max())
            xs = np.linspace(wall - top / math.tan(phi), wall, 2)
            ax.plot(xs, (xs - xs[0]) * math.tan(phi), color="tab:red", lw=1, label=f"slope at phi = {r['friction_deg']:g} deg")
        ax.set_xlabel("x [m] (end wall on the right)"); ax.set_ylabel("z [m]"); ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=7, loc="upper left"); ax.set_title(f"{study}: surface profile", fontsize=9)
        fig.tight_layout(); fig.savefig(out / "profile.png"); plt.close(fig); written.append("profile.png")
    elif study == "blade":
        fig, ax = plt.subplots(figsize=(6.5, 3.4), dpi=110)
        xh, f = np.asarray(r["travel_m"]), np.asarray(r["force_history_n"])
        ax.plot(xh, f[:, 0], label="horizontal (resisting travel)")
        ax.plot(xh, f[:, 2], label="vertical (down +)")
        ax.axhline(r["fee_horizontal_force_n"], color="tab:blue", ls=":", lw=1, label="FEE horizontal, q = 0")
        ax.axhline(r["fee_surcharged_horizontal_force_n"], color="tab:blue", ls="--", lw=1,
                   label="FEE horizontal, measured heap q")
        ax.axhline(r["fee_surcharged_vertical_force_n"], color="tab:orange", ls="--", lw=1, label="FEE vertical, q")
        ax.axvspan(0.5 * xh.max(), xh.max(), color="0.9", zorder=0, label="averaged (steady) window")
        ax.set_xlabel("blade displacement [m]"); ax.set_ylabel("force [N]"); ax.legend(fontsize=7)
        ax.set_title("blade: force against displacement", fontsize=9)
        fig.tight_layout(); fig.savefig(out / "force.png"); plt.close(fig); written.append("force.png")
    else:
        fig, ax = plt.subplots(figsize=(4.5, 4.5), dpi=110)
        ax.plot(np.asarray(r["sigma_zz_pa"]) / 1e3, r["height_m"], "o", ms=4, label="MPM (layer mean)")
        ax.plot(np.asarray(r["expected_pa"]) / 1e3, r["height_m"], "k-", lw=1, label="g * mass above / area")
        ax.set_xlabel("vertical stress [kPa]"); ax.set_ylabel("height [m]"); ax.legend(fontsize=7)
        ax.set_title(f"hydrostatic: max error {100 * r['max_rel_error']:.1f} %", fontsize=9)
        fig.tight_layout(); fig.savefig(out / "stress.png"); plt.close(fig); written.append("stress.png")
    return written


def _render(solver, study: str, out: Path) -> list[str]:
    """particles.png (side view x-z, coloured by pressure) and particles.ply of the final state."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    d = solver.export(0)
    x = d["x"]
    p = -np.trace(d["stress"], axis1=1, axis2=2) / 3.0
    fig, ax = plt.subplots(figsize=(7, 3.2), dpi=110)
    ms = max(0.3, 4000.0 / max(len(x), 1))
    sc = ax.scatter(x[:, 0], x[:, 2], c=p / 1e3, s=ms, cmap="viridis", linewidths=0)
    fig.colorbar(sc, ax=ax, label="pressure [kPa]")
    if study == "blade" and hasattr(solver, "tool_pose"):
        pos, _ = solver.tool_pose(0)
        ax.plot([pos[0]], [pos[2]], "r^", ms=6, label="blade tip")
        ax.legend(fontsize=7)
    ax.set_aspect("equal", adjustable="datalim"); ax.set_xlabel("x [m]"); ax.set_ylabel("z [m]")
    ax.set_title(f"{study}: final particles ({len(x)}), side view", fontsize=9)
    fig.tight_layout(); fig.savefig(out / "particles.png"); plt.close(fig)
    solver.write_ply(0, out / "particles.ply")
    return ["particles.png", "particles.ply"]


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def run_study(a) -> dict:
    """Run the study described by parsed args `a`; returns the summary (also written to a.out)."""
    for k, v in DEFAULTS[a.study].items():
        if getattr(a, k) is None:
            setattr(a, k, v)
    _check(a)
    out = Path(a.out or f"out/soil/{a.study}")
    out.mkdir(parents=True, exist_ok=True)
    total, fn, kw = _run(a)
    t0 = time.perf_counter()
    with _Tracker(total, enabled=not a.no_progress) as tr:
        r = fn()
    wall = time.perf_counter() - t0
    if a.study == "repose":
        r["cohesion_pa"] = a.cohesion
    rows = figures(a.study, r)
    files = _plots(a.study, r, kw, out)
    if not a.no_render and tr.solver is not None:
        files += _render(tr.solver, a.study, out)
    summary = {"study": a.study, "parameters": {k: v for k, v in kw.items() if v is not None},
               "dx": r.get("dx"), "wall_s": round(wall, 2),
               "figures": [{"name": n, "measured": _jsonable(m), "reference": _jsonable(ref), "criterion": c,
                            "ok": ok if ok is None else bool(ok)} for n, m, ref, c, ok in rows],
               "result": {k: _jsonable(v) for k, v in r.items()}, "files": files}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return "nan"
    return f"{v:.4g}"


def main(argv: list[str]) -> int:
    a = _parser().parse_args(argv)
    try:
        s = run_study(a)
    except (StudyError, ValueError) as e:
        print(f"lhd soil: {e}", file=sys.stderr)
        return 2
    print(f"lhd soil {s['study']}: dx = {s['dx']} m, {s['wall_s']:.1f} s wall")
    print(f"  {'figure':<32} {'measured':>11} {'reference':>11}  criterion")
    for f in s["figures"]:
        ok = "" if f["ok"] is None else ("  [ok]" if f["ok"] else "  [NOT MET]")
        meas = "nan" if f["measured"] is None else _fmt(f["measured"])  # NaN is stored as null in the JSON
        print(f"  {f['name']:<32} {meas:>11} {_fmt(f['reference']):>11}  {f['criterion']}{ok}")
    out = Path(a.out or f"out/soil/{a.study}")
    print(f"  wrote {out}/summary.json" + "".join(f", {n}" for n in s["files"]))
    return 0
