"""The first demo: settle a default pile, push a bucket into it at 1.6 m/s, curl it, print
the mass inside the bucket and a summary of the force history, and write a point cloud
(.ply) and an Open3D image (.png) of the result to the output folder."""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def render_png(points: np.ndarray, colors: np.ndarray, boxes: list, path: Path, eye, center) -> str:
    """Render the point cloud (and tool boxes as lines) with Open3D's offscreen renderer;
    fall back to a matplotlib scatter of the same cloud if that fails. Returns the method."""
    try:
        import open3d as o3d
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        pcd.colors = o3d.utility.Vector3dVector(np.clip(colors, 0, 1))
        r = o3d.visualization.rendering.OffscreenRenderer(1280, 720)
        mat = o3d.visualization.rendering.MaterialRecord()
        mat.shader = "defaultUnlit"
        mat.point_size = 4.0
        r.scene.set_background([1.0, 1.0, 1.0, 1.0])
        r.scene.add_geometry("soil", pcd, mat)
        lm = o3d.visualization.rendering.MaterialRecord()
        lm.shader = "unlitLine"
        lm.line_width = 3.0
        for i, (c, R, h) in enumerate(boxes):
            ob = o3d.geometry.OrientedBoundingBox(np.asarray(c, float), np.asarray(R, float), 2 * np.asarray(h, float))
            ls = o3d.geometry.LineSet.create_from_oriented_bounding_box(ob)
            ls.paint_uniform_color([0.1, 0.2, 0.8])
            r.scene.add_geometry(f"tool{i}", ls, lm)
        r.setup_camera(55.0, np.asarray(center, float), np.asarray(eye, float), np.array([0.0, 0.0, 1.0]))
        img = r.render_to_image()
        o3d.io.write_image(str(path), img)
        return "open3d-offscreen"
    except Exception as e:  # headless machine without a working renderer
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig = plt.figure(figsize=(12.8, 7.2))
        ax = fig.add_subplot(projection="3d")
        ax.scatter(points[:, 0], points[:, 1], points[:, 2], c=np.clip(colors, 0, 1), s=1)
        ax.view_init(elev=25, azim=-140)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        fig.savefig(path, dpi=100)
        plt.close(fig)
        return f"matplotlib-fallback ({type(e).__name__}: {e})"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="lhd demo", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/demo", help="output folder")
    ap.add_argument("--preset", default="train", choices=["train", "train_fast", "fidelity"])
    ap.add_argument("--shape", default="convex", choices=["convex", "concave", "left_skewed", "right_skewed"])
    ap.add_argument("--push", type=float, default=2.0, help="seconds of pushing at --speed")
    ap.add_argument("--speed", type=float, default=1.6)
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    from . import piles
    from .config import load_soil_config
    from .solver import MPMSolver
    from .tools import hull_world, make_bucket
    from lhd_common.geometry import quat_to_matrix
    cfg = load_soil_config(preset=a.preset)
    mp = int(1.15 * cfg.pile.mass / (cfg.material.density - cfg.material.density_spread) /
             (cfg.resolution.dx ** 3 / cfg.resolution.particles_per_cell))
    s = MPMSolver(1, mp, cfg)
    print(f"[demo] settling/loading the default {a.shape} pile ({cfg.pile.mass / 1e3:.0f} t, dx {cfg.resolution.dx} m)...", flush=True)
    meta = piles.default_pile(s, 0, a.shape)
    print(f"[demo] pile: {s.particle_count(0)} particles, {s.total_mass(0) / 1e3:.1f} t, density {meta['density']:.0f} kg/m^3 "
          f"({time.time() - t0:.1f} s)", flush=True)
    bucket = make_bucket()
    s.set_tool_geometry(bucket)
    yc, xe = s.pile_edge(0)
    x0 = float(np.nanmin(xe)) - 0.4
    pos, quat = np.array([x0, 0.0, 0.08]), np.array([0.0, 0.0, 0.0, 1.0])
    dt = 0.02
    hist = []
    m0 = s.total_mass(0)

    def run(T, v, w, phase):
        nonlocal pos, quat
        s.set_tool_state(pos, quat, v, w)
        for _ in range(int(round(T / dt))):
            r = s.step(dt)
            hist.append((phase, s.time, *r.force[0], *r.torque[0]))
        pos, quat = s.tool_pose(0)

    t1 = time.time()
    run(a.push, [a.speed, 0, 0], [0, 0, 0], "push")
    run(1.0, [0.3, 0, 0.35], [0, -0.7, 0], "curl")   # tilt the bucket up (edge rises)
    run(0.6, [0, 0, 0.4], [0, 0, 0], "lift")
    sim_wall = time.time() - t1
    hull = hull_world(bucket, pos, quat)
    m_in = s.mass_in_hull(0, hull)
    h = np.array([row[2:] for row in hist])
    phases = np.array([row[0] for row in hist])
    summ = {}
    for ph in ("push", "curl", "lift"):
        f = h[phases == ph]
        summ[ph] = {"mean_force_N": f[:, :3].mean(0).round(0).tolist(), "max_abs_force_N": np.abs(f[:, :3]).max(0).round(0).tolist(),
                    "mean_torque_Nm": f[:, 3:].mean(0).round(0).tolist()}
    ply = s.write_ply(0, out / "soil.ply")
    d = s.export(0)
    R = quat_to_matrix(quat)
    boxes = [(pos + R @ np.asarray(p.center), R @ quat_to_matrix(p.quat), p.half_extents) for p in bucket.parts]
    inb = np.zeros(len(d["x"]), bool)
    from .measure import inside_hull
    inb = inside_hull(d["x"], hull)
    t = np.clip(d["x"][:, 2] / 3.0, 0, 1)
    col = np.stack([0.45 + 0.4 * t, 0.38 + 0.3 * t, 0.3 + 0.15 * t], 1)
    col[inb] = [0.9, 0.45, 0.1]
    how = render_png(d["x"], col, boxes, out / "soil.png", eye=pos + np.array([-6.0, -7.0, 5.0]), center=pos + np.array([2.5, 0.0, -0.5]))
    summary = {"mass_in_bucket_kg": round(m_in, 1), "pile_mass_kg": round(m0, 1), "mass_conserved": s.total_mass(0) == m0,
               "particles": s.particle_count(0), "simulated_s": round(s.time, 3), "wall_s_dig": round(sim_wall, 2),
               "force_summary": summ, "ply": str(ply), "png": str(out / "soil.png"), "render": how}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    np.savetxt(out / "force_history.csv", h, delimiter=",", header="t,fx,fy,fz,tx,ty,tz (N, N*m; t = sim time)"[2:],
               comments="# ") if False else np.savetxt(
        out / "force_history.csv", np.column_stack([[r[1] for r in hist], h]), delimiter=",",
        header="t_s,fx_N,fy_N,fz_N,tx_Nm,ty_Nm,tz_Nm (reaction of the soil on the bucket, world frame)")
    print(f"[demo] mass inside the bucket: {m_in / 1e3:.2f} t")
    for ph, v in summ.items():
        print(f"[demo] {ph:5s}: mean force {v['mean_force_N']} N, max |force| {v['max_abs_force_N']} N")
    print(f"[demo] dig of {s.time:.1f} s simulated took {sim_wall:.1f} s wall; wrote {out / 'soil.png'} ({how}), {ply}, force_history.csv")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
