"""Recordings of loadings: one compact `.npz` file per loading (`lhd demo --record`, `lhd eval
--record`), read back by `lhd view` (lhd_taichi/viewer.py) and the renderer.

Format `lhd-recording`, version 1 (numpy .npz, compressed). F frames, P_f particles in frame f
(concatenated, `p_offsets` (F+1,) delimit the frames), B vehicle boxes, L links:

    format, version                     "lhd-recording", 1
    meta                                JSON: loading index, controller, target_y, capacity [kg],
                                        control_dt, record_every, subsample, drift, result record
    t, mass, fill (F,)                  time [s], mass in the bucket [kg], fill fraction
    actions (F, 4)                      throttle, steer, lift, tilt in [-1, 1] (the action taken at t)
    reward (F,), term_<name> (F,)       the MA's reward and its terms of the control step that ended
                                        at t (NaN in the first frame)
    p_offsets (F+1,) int64              particle ranges per frame
    px (N, 3) f4                        particle positions [m] (every `subsample`-th particle, and all
                                        particles in the bucket)
    speed (N,) f2 [m/s], pressure (N,) f4 [Pa] (compression +), plastic (N,) f2 (mobilised
    Mohr-Coulomb strength, 1 = yielding), state (N,) u1 (0 active, 1 settling, 2 asleep, 3 failed),
    in_bucket (N,) bool
    box_c (F, B, 3) f4, box_R (F, B, 3, 3) f4, box_he (B, 3) f4, box_kind (B,) str
                                        the loader's collision boxes (frame, boom, bucket plates,
                                        wheels as their bounding boxes)
    link_names (L,), link_pos (F, L, 3) f4, link_quat (F, L, 4) f4 (xyzw)   the PyBullet link frames
    bucket_pos (F, 3), bucket_quat (F, 4)
    ma_depth (F, 1, h, w) u1            the Mucking Agent's on-board depth image (near = 0)
    mpa_depth (1, H, W) u1              the Mucking Position Agent's drift camera before the loading

`Recording.load(path)` checks format and version and raises `RecordingError` naming them.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "lhd-recording"
VERSION = 1
FIELDS = ("height", "speed", "pressure", "plastic", "state")
REWARD_TERMS = ("r_p", "r_l", "C", "W", "p_w")
FIELD_UNITS = {"height": "m", "speed": "m/s", "pressure": "kPa", "plastic": "-", "state": ""}


class RecordingError(ValueError):
    """An unreadable recording or a bad request about one (the message names the file/field)."""


def check_field(name: str) -> str:
    if name not in FIELDS:
        raise RecordingError(f"unknown colour field '{name}' (known: {', '.join(FIELDS)})")
    return name


def _u8(depth) -> np.ndarray:
    d = np.asarray(depth)
    if d.dtype == np.uint8:
        return d.copy()
    return (np.clip(d, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def mobilised_strength(stress: np.ndarray, friction_deg: float, cohesion: float) -> np.ndarray:
    """Mohr-Coulomb mobilised strength of each particle's stress (n, 3, 3), tension positive:
    (s1 - s3) / (2 c cos(phi) - (s1 + s3) sin(phi)), 0 = isotropic, 1 = on the yield surface
    (plastic flow). Stress-free particles (at the apex) count as 0."""
    s = np.linalg.eigvalsh(0.5 * (stress + np.swapaxes(stress, 1, 2)))
    s1, s3 = s[:, 2], s[:, 0]
    phi = math.radians(friction_deg)
    cap = 2.0 * cohesion * math.cos(phi) - (s1 + s3) * math.sin(phi)
    out = np.where(cap > 1e-6, (s1 - s3) / np.maximum(cap, 1e-6), 0.0)
    return np.clip(out, 0.0, 1.5)


def link_poses(vehicle) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(names, positions (L, 3), quaternions (L, 4)) of the loader's link frames (PyBullet)."""
    names, pos, quat = ["rear_frame"], [], []
    p0, q0 = vehicle.base_pose()
    pos.append(p0); quat.append(q0)
    for n, j in getattr(vehicle, "link", {}).items():
        ls = vehicle._p_link(vehicle.body, j, computeForwardKinematics=1)
        names.append(n); pos.append(np.asarray(ls[4])); quat.append(np.asarray(ls[5]))
    return names, np.asarray(pos, np.float32), np.asarray(quat, np.float32)


def box_kinds(vehicle) -> list[str]:
    """A kind per vehicle box of `vehicle_boxes()`: its link name, 'wheel' for the wheels."""
    kinds = [str(b[0]) for b in vehicle.mass_layout.boxes]
    return kinds + ["wheel"] * len(vehicle.j_wheels)


def snapshot(env, action=None, info: dict | None = None, obs: dict | None = None, subsample: int = 1) -> dict:
    """One frame of a MuckingEnv (index env.index of its world): particles with their fields,
    the loader's boxes and link frames, the MA's depth image, mass, fill, action, reward terms."""
    w, i = env.world, env.index
    soil = w.soil
    d = soil.export(i) if soil.particle_count(i) > 0 else {
        "x": np.zeros((0, 3)), "v": np.zeros((0, 3)), "stress": np.zeros((0, 3, 3)), "state": np.zeros(0, int)}
    x = d["x"]
    inb = w._in_bucket_mask(i) if len(x) else np.zeros(0, bool)
    inb = inb[:len(x)] if len(inb) >= len(x) else np.zeros(len(x), bool)
    keep = np.ones(len(x), bool)
    if subsample > 1:
        keep = np.zeros(len(x), bool)
        keep[::subsample] = True
        keep |= inb
    mat = soil.material(i) if hasattr(soil, "material") else w.soil_cfg.material
    frame = {
        "px": x[keep].astype(np.float32),
        "speed": np.linalg.norm(d["v"][keep], axis=1).astype(np.float16),
        "pressure": (-np.trace(d["stress"][keep], axis1=1, axis2=2) / 3.0).astype(np.float32),
        "plastic": mobilised_strength(d["stress"][keep], mat.friction_angle_deg, mat.cohesion).astype(np.float16),
        "state": np.asarray(d["state"])[keep].astype(np.uint8),
        "in_bucket": inb[keep],
    }
    veh = w.vehicles[i]
    boxes = w.vehicle_boxes(i)
    frame["box_c"] = np.asarray([b[0] for b in boxes], np.float32)
    frame["box_R"] = np.asarray([b[1] for b in boxes], np.float32)
    frame["box_he"] = np.asarray([b[2] for b in boxes], np.float32)
    names, lp, lq = link_poses(veh)
    frame["link_names"], frame["link_pos"], frame["link_quat"] = names, lp, lq
    bp, bq = veh.bucket_pose()
    frame["bucket_pos"], frame["bucket_quat"] = np.asarray(bp, np.float32), np.asarray(bq, np.float32)
    m = w.measure(i)
    frame["t"] = float(m.t) if m is not None else 0.0
    frame["mass"] = float(w.loaded_mass(i))
    frame["fill"] = frame["mass"] / float(env.cfg.capacity)
    frame["actions"] = np.zeros(4, np.float32) if action is None else np.asarray(action, np.float32).reshape(4)
    info = info or {}
    frame["terms"] = {k: float(v) for k, v in info.items()
                      if (k in REWARD_TERMS or k.startswith("reward")) and isinstance(v, (int, float, np.floating))}
    if obs is not None and "depth" in obs:
        frame["ma_depth"] = _u8(obs["depth"])
    try:
        frame["box_kind"] = box_kinds(veh)
    except Exception:
        frame["box_kind"] = ["box"] * len(boxes)
    return frame


@dataclass
class Recording:
    """A loading's frames (a list of snapshot dicts) with its metadata."""
    meta: dict = field(default_factory=dict)
    frames: list = field(default_factory=list)
    mpa_depth: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.frames)

    def add(self, frame: dict) -> None:
        self.frames.append(frame)

    # ------------------------------------------------------------------ write
    def save(self, path: str | os.PathLike, compressed: bool = True) -> Path:
        if not self.frames:
            raise RecordingError(f"{path}: a recording needs at least one frame")
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        F = self.frames
        n = [len(f["px"]) for f in F]
        arr: dict[str, Any] = {
            "format": np.array(FORMAT), "version": np.array(VERSION),
            "meta": np.array(json.dumps(self.meta, default=_json_default)),
            "t": np.array([f["t"] for f in F], np.float32), "mass": np.array([f["mass"] for f in F], np.float32),
            "fill": np.array([f["fill"] for f in F], np.float32),
            "actions": np.stack([f["actions"] for f in F]).astype(np.float32),
            "p_offsets": np.concatenate([[0], np.cumsum(n)]).astype(np.int64),
            "box_c": np.stack([f["box_c"] for f in F]), "box_R": np.stack([f["box_R"] for f in F]),
            "box_he": F[0]["box_he"], "box_kind": np.array(F[0]["box_kind"]),
            "link_names": np.array(F[0]["link_names"]), "link_pos": np.stack([f["link_pos"] for f in F]),
            "link_quat": np.stack([f["link_quat"] for f in F]),
            "bucket_pos": np.stack([f["bucket_pos"] for f in F]), "bucket_quat": np.stack([f["bucket_quat"] for f in F]),
        }
        for k, dt in (("px", np.float32), ("speed", np.float16), ("pressure", np.float32), ("plastic", np.float16),
                      ("state", np.uint8), ("in_bucket", bool)):
            arr[k] = np.concatenate([np.asarray(f[k], dt) for f in F]) if sum(n) else np.zeros((0, 3) if k == "px" else 0, dt)
        names = sorted({k for f in F for k in f.get("terms", {})})
        arr["reward"] = np.array([f.get("terms", {}).get("reward", np.nan) for f in F], np.float32)
        for k in names:
            if k != "reward":
                arr[f"term_{k}"] = np.array([f.get("terms", {}).get(k, np.nan) for f in F], np.float32)
        if all("ma_depth" in f for f in F):
            arr["ma_depth"] = np.stack([f["ma_depth"] for f in F])
        if self.mpa_depth is not None:
            arr["mpa_depth"] = _u8(self.mpa_depth)
        (np.savez_compressed if compressed else np.savez)(path, **arr)
        return path

    # ------------------------------------------------------------------ read
    @classmethod
    def load(cls, path: str | os.PathLike) -> "Recording":
        path = Path(path)
        if not path.is_file():
            raise RecordingError(f"{path}: no such recording")
        try:
            z = np.load(path, allow_pickle=False)
        except Exception as e:
            raise RecordingError(f"{path}: not a readable .npz recording ({type(e).__name__}: {e})") from e
        with z:
            if "format" not in z.files or str(z["format"]) != FORMAT:
                raise RecordingError(f"{path}: not an {FORMAT} file (its 'format' entry is "
                                     f"{str(z['format']) if 'format' in z.files else 'missing'})")
            v = int(z["version"]) if "version" in z.files else -1
            if v != VERSION:
                raise RecordingError(f"{path}: recording format version {v}; this lhd reads version {VERSION} "
                                     f"(record it again with this version)")
            d = {k: z[k] for k in z.files}
        meta = json.loads(str(d["meta"]))
        off = d["p_offsets"]
        terms = {k[5:]: d[k] for k in d if k.startswith("term_")}
        frames = []
        for f in range(len(d["t"])):
            a, b = int(off[f]), int(off[f + 1])
            fr = {k: d[k][a:b] for k in ("px", "speed", "pressure", "plastic", "state", "in_bucket")}
            fr.update({"t": float(d["t"][f]), "mass": float(d["mass"][f]), "fill": float(d["fill"][f]),
                       "actions": d["actions"][f], "box_c": d["box_c"][f], "box_R": d["box_R"][f],
                       "box_he": d["box_he"], "box_kind": [str(s) for s in d["box_kind"]],
                       "link_names": [str(s) for s in d["link_names"]], "link_pos": d["link_pos"][f],
                       "link_quat": d["link_quat"][f], "bucket_pos": d["bucket_pos"][f],
                       "bucket_quat": d["bucket_quat"][f],
                       "terms": {"reward": float(d["reward"][f]), **{k: float(v[f]) for k, v in terms.items()}}})
            if "ma_depth" in d:
                fr["ma_depth"] = d["ma_depth"][f]
            frames.append(fr)
        return cls(meta=meta, frames=frames, mpa_depth=d.get("mpa_depth"))


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    return str(o)


def drift_meta(drift) -> dict:
    """The drift's geometry for a recording's meta (so the viewer draws the same drift)."""
    import dataclasses
    try:
        return {k: v for k, v in dataclasses.asdict(drift).items() if isinstance(v, (int, float, str, bool))}
    except TypeError:
        return {}


def subsampled(frame: dict, k: int) -> dict:
    """The frame with every k-th particle kept (and every particle in the bucket)."""
    if k <= 1:
        return frame
    n = len(frame["px"])
    keep = np.zeros(n, bool)
    keep[::k] = True
    keep |= np.asarray(frame["in_bucket"], bool)
    out = dict(frame)
    for key in PARTICLE_KEYS:
        out[key] = np.asarray(frame[key])[keep]
    return out


PARTICLE_KEYS = ("px", "speed", "pressure", "plastic", "state", "in_bucket")


class LoadingRecorder:
    """Records loadings of a MuckingEnv, one file per loading: `begin` after the env's reset,
    `step` before each env.step (with the action about to be taken and the previous step's
    info), `end` with the loading's record. A frame every `every` control steps; `subsample`
    keeps every k-th particle in the file (and all in the bucket). `keep_frames` keeps the
    full-resolution frames of the last loading in `.frames` (the demo renders them)."""

    def __init__(self, out_dir: str | os.PathLike, every: int = 8, subsample: int = 1, meta: dict | None = None,
                 keep_frames: bool = False):
        if every < 1 or subsample < 1:
            raise ValueError(f"record every ({every}) and subsample ({subsample}) must be >= 1")
        self.out_dir, self.every, self.subsample = Path(out_dir), int(every), int(subsample)
        self.meta, self.keep_frames = dict(meta or {}), keep_frames
        self.rec: Recording | None = None
        self.frames: list = []
        self.paths: list[Path] = []
        self._step = 0

    def begin(self, env, index: int, **meta) -> None:
        u = getattr(env, "unwrapped", env)
        if not all(hasattr(u, k) for k in ("world", "index", "cfg", "position_observation")):
            raise ValueError(f"recording needs an lhd Mucking environment (lhd/Mucking-v0), got {type(u).__name__}")
        cfg = u.cfg
        m = {**self.meta, **meta, "loading_index": int(index), "control_dt": float(cfg.control_dt),
             "capacity": float(cfg.capacity), "record_every": self.every, "subsample": self.subsample,
             "drift": drift_meta(u.world.drift)}
        self.rec = Recording(meta=m, mpa_depth=_u8(u.position_observation()))
        self.frames, self._step, self._index = [], 0, int(index)

    def step(self, env, action, obs=None, info=None) -> None:
        if self.rec is None:
            raise RuntimeError("LoadingRecorder.step before begin")
        if self._step % self.every == 0:
            fr = snapshot(getattr(env, "unwrapped", env), action, info, obs)
            if self.keep_frames:
                self.frames.append(fr)
            self.rec.add(subsampled(fr, self.subsample))
        self._step += 1

    def end(self, result: dict | None = None) -> Path:
        self.rec.meta["result"] = {k: v for k, v in (result or {}).items() if isinstance(v, (int, float, str, bool))}
        p = self.rec.save(self.out_dir / f"loading_{self._index:04d}.npz")
        self.paths.append(p)
        self.rec = None
        return p
