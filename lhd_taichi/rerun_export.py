"""A recording (lhd_taichi/recording.py) as a Rerun `.rrd` file (`lhd view FILE --rrd OUT.rrd`), for
the Rerun viewer (`rerun OUT.rrd`, rerun-sdk 0.41, the `viewer` extra of pyproject.toml).

Entities (world frame: z up, metres; one timeline `time`, a duration in seconds since the start
of the loading, and a `frame` sequence):

    world                       ViewCoordinates RIGHT_HAND_Z_UP (static)
    world/drift                 Mesh3D: the shaded drift surface of the renderer (static)
    world/soil                  Points3D: the particles outside the bucket coloured by `field`
                                (the renderer's colours and shading), with AnyValues speed [m/s],
                                pressure [kPa], plastic [-], state per point
    world/soil/in_bucket        Points3D: the bucket's contents (larger points)
    world/loader/boxes          Boxes3D: frames, boom and bucket plates (solid, coloured by kind)
    world/loader/wheels         Cylinders3D: the wheels
    world/loader/links/<name>   Transform3D + TransformAxes3D: the PyBullet link frames
    world/loader/bucket_frame   Transform3D + TransformAxes3D: the bucket pose
    cameras/ma_depth            DepthImage: the Mucking Agent's on-board depth image (normalised:
                                0 = near .. 1 = the camera's far range; meter = 255 on the u8 image)
    cameras/mpa_depth           DepthImage: the Mucking Position Agent's drift camera (static)
    bucket/mass_t, bucket/fill  Scalars
    actions/<throttle|steer|lift|tilt>   Scalars in [-1, 1]
    reward/total, reward/<term>          Scalars (the MA's reward and its terms; none in frame 0)

rerun is imported only here, when an export is asked for.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .recording import Recording, RecordingError, check_field

ACTIONS = ("throttle", "steer", "lift", "tilt")
RERUN_VERSION = "0.41.0"
_KIND_RGB = {"bucket": (118, 118, 128), "frame": (242, 178, 31)}


def _import_rerun():
    try:
        import rerun as rr
    except ImportError as e:
        raise RecordingError(f"the .rrd export needs rerun-sdk ({e}); install it with "
                             f"`pip install rerun-sdk=={RERUN_VERSION}` (or `pip install -e .[viewer]`)") from e
    return rr


def _rgb8(c: np.ndarray) -> np.ndarray:
    return (255.0 * np.clip(np.asarray(c, float), 0, 1) + 0.5).astype(np.uint8)


def _quat_xyzw(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation
    return Rotation.from_matrix(np.asarray(R, float)).as_quat().astype(np.float32)  # (x, y, z, w)


def export_rrd(rec: Recording, path: str | os.PathLike, field: str = "height", application_id: str = "lhd_taichi",
               progress: bool = False) -> tuple[Path, dict]:
    """Write `rec` to the Rerun file `path`; returns (path, counts of what was logged per entity kind)."""
    from .render import _bake, _drift_panels, frame_colors
    from .viewer import _drift
    check_field(field)
    if not len(rec):
        raise RecordingError("the recording has no frames")
    rr = _import_rerun()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stream = rr.RecordingStream(application_id, recording_id=f"{path.stem}")
    stream.save(str(path))
    counts = {"frames": 0, "points": 0, "boxes": 0, "links": 0, "depth": 0, "scalars": 0}
    stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    V, N, T, C = _drift_panels(_drift(rec.meta))
    stream.log("world/drift", rr.Mesh3D(vertex_positions=V.astype(np.float32), triangle_indices=T,
                                        vertex_normals=N.astype(np.float32), vertex_colors=_rgb8(_bake(C, N))),
               static=True)
    if rec.mpa_depth is not None:
        stream.log("cameras/mpa_depth", rr.DepthImage(np.asarray(rec.mpa_depth)[0], meter=255.0), static=True)
        counts["depth"] += 1
    frames = rec.frames
    if progress:
        from tqdm import tqdm
        frames = tqdm(frames, desc="rrd", unit="frame")
    for k, fr in enumerate(frames):
        stream.set_time("frame", sequence=k)
        stream.set_time("time", duration=float(fr["t"]))
        x = np.asarray(fr["px"], np.float32)
        if len(x):
            col = _rgb8(frame_colors(fr, field))
            inb = np.asarray(fr.get("in_bucket", np.zeros(len(x), bool)), bool)
            vals = {"speed": np.asarray(fr["speed"], np.float32), "pressure_kpa": np.asarray(fr["pressure"], np.float32) / 1e3,
                    "plastic": np.asarray(fr["plastic"], np.float32), "state": np.asarray(fr["state"], np.uint8)}
            for name, sel, r in (("world/soil", ~inb, 2.0), ("world/soil/in_bucket", inb, 4.0)):
                stream.log(name, rr.Points3D(x[sel], colors=col[sel], radii=rr.Radius.ui_points(r)),
                           rr.AnyValues(**{key: v[sel] for key, v in vals.items()}))
            counts["points"] += len(x)
        kinds = list(fr.get("box_kind") or ["frame"] * len(fr["box_c"]))
        c, R, he = np.asarray(fr["box_c"], np.float32), np.asarray(fr["box_R"], np.float32), np.asarray(fr["box_he"], np.float32)
        if len(c):
            wheel = np.array([kd == "wheel" for kd in kinds[:len(c)]] + [False] * (len(c) - len(kinds)), bool)
            box = ~wheel
            if box.any():
                stream.log("world/loader/boxes", rr.Boxes3D(
                    centers=c[box], half_sizes=he[box], quaternions=[rr.Quaternion(xyzw=q) for q in _quat_xyzw(R[box])],
                    colors=[_KIND_RGB["bucket" if kinds[j] == "bucket" else "frame"] for j in np.flatnonzero(box)],
                    fill_mode=rr.components.FillMode.Solid))
            if wheel.any():  # a cylinder's axis is z; the wheel's axle is its box's y axis
                to_y = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
                stream.log("world/loader/wheels", rr.Cylinders3D(
                    lengths=2 * he[wheel, 1], radii=he[wheel, 0], centers=c[wheel],
                    quaternions=[rr.Quaternion(xyzw=q) for q in _quat_xyzw(R[wheel] @ to_y)],
                    colors=[(26, 26, 28)] * int(wheel.sum()), fill_mode=rr.components.FillMode.Solid))
            counts["boxes"] += len(c)
        for name, p, q in zip(fr.get("link_names", []), np.asarray(fr.get("link_pos", np.zeros((0, 3)))),
                              np.asarray(fr.get("link_quat", np.zeros((0, 4))))):
            stream.log(f"world/loader/links/{name}", rr.Transform3D(translation=p, quaternion=rr.Quaternion(xyzw=q)),
                       rr.TransformAxes3D(0.5))
            counts["links"] += 1
        stream.log("world/loader/bucket_frame", rr.Transform3D(
            translation=np.asarray(fr["bucket_pos"], np.float32),
            quaternion=rr.Quaternion(xyzw=np.asarray(fr["bucket_quat"], np.float32))), rr.TransformAxes3D(1.0))
        if fr.get("ma_depth") is not None:
            stream.log("cameras/ma_depth", rr.DepthImage(np.asarray(fr["ma_depth"])[0], meter=255.0))
            counts["depth"] += 1
        scal = {"bucket/mass_t": fr["mass"] / 1e3, "bucket/fill": fr["fill"]}
        a = np.asarray(fr.get("actions", np.zeros(4)), float)
        scal.update({f"actions/{n}": a[j] for j, n in enumerate(ACTIONS) if j < len(a)})
        for key, v in (fr.get("terms") or {}).items():
            scal["reward/total" if key == "reward" else f"reward/{key}"] = v
        for key, v in scal.items():
            if v is not None and np.isfinite(v):
                stream.log(key, rr.Scalars(float(v)))
                counts["scalars"] += 1
        counts["frames"] += 1
    stream.flush()
    stream.disconnect()
    return path, counts


def rrd_contents(path: str | os.PathLike) -> dict:
    """{entity path: rows logged on the `time` timeline (static entities: 0)} of an .rrd file
    (rerun's RrdReader); for the tests and `lhd view --info`-style checks."""
    rr = _import_rerun()  # noqa: F841 (the reader needs the bindings)
    from rerun.chunk import RrdReader
    out: dict[str, int] = {}
    for ch in RrdReader(str(path)).stream():
        if ch.is_empty or ch.entity_path.startswith("/__"):
            continue
        rows = ch.num_rows if "time" in ch.timeline_names else 0
        out[ch.entity_path] = out.get(ch.entity_path, 0) + rows
    return out
