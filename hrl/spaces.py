"""Observation handling shared by the replay buffer, the networks and the controllers.

Any Gymnasium `Box` or `Dict` of `Box` spaces is accepted:

* a key whose space has >= 2 dimensions is an *image*: shape (H, W) or (C, H, W). It is stored as uint8
  codes. A uint8 space is stored as is; a float space is quantised linearly between its (finite) low and
  high bounds to 0..255. The networks see every image as float in [0, 1], shape (B, C, H, W).
* 1-D keys are *vector* parts, concatenated in sorted key order into one float32 vector.
* a plain Box observation is the single key "obs" (an image if >= 2-D, else a vector).

`ObsCodec.encode(obs)` turns one observation (or a batch) into the stored codes; `ObsCodec.to_torch(codes)`
turns codes into network inputs. Online action selection goes through the same encode -> to_torch, so the
policy sees exactly what it was trained on.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from gymnasium import spaces


@dataclass
class ImageKey:
    name: str
    shape: tuple[int, int, int]       # (C, H, W)
    raw_ndim: int                     # 2 or 3 (how the env delivers it)
    low: float
    high: float
    is_uint8: bool


class ObsCodec:
    def __init__(self, space: spaces.Space):
        if isinstance(space, spaces.Box):
            self.single_key = True
            items = {"obs": space}
        elif isinstance(space, spaces.Dict):
            self.single_key = False
            items = dict(space.spaces)
        else:
            raise TypeError(f"observation space must be Box or Dict of Box, got {type(space).__name__}")
        self.images: list[ImageKey] = []
        self.vector_keys: list[tuple[str, int]] = []
        for name in sorted(items):
            sp = items[name]
            if not isinstance(sp, spaces.Box):
                raise TypeError(f"observation key '{name}' must be a Box space, got {type(sp).__name__}")
            if len(sp.shape) >= 2:
                if len(sp.shape) > 3:
                    raise ValueError(f"image key '{name}' must be (H, W) or (C, H, W), got shape {sp.shape}")
                shape = (1, *sp.shape) if len(sp.shape) == 2 else tuple(sp.shape)
                is_u8 = sp.dtype == np.uint8
                lo, hi = (0.0, 255.0) if is_u8 else (float(np.min(sp.low)), float(np.max(sp.high)))
                if not is_u8 and not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
                    raise ValueError(f"image key '{name}': a float image needs finite low < high bounds to be "
                                     f"stored as uint8 (got low={lo}, high={hi}); give its Box finite bounds")
                self.images.append(ImageKey(name, shape, len(sp.shape), lo, hi, is_u8))
            elif len(sp.shape) == 1:
                self.vector_keys.append((name, int(sp.shape[0])))
            elif len(sp.shape) == 0:
                self.vector_keys.append((name, 1))
            else:
                raise ValueError(f"observation key '{name}' has an empty shape")
        self.vector_dim = sum(d for _, d in self.vector_keys)
        self.space = space

    # ---- numpy side ---------------------------------------------------------------------------------------
    def storage_specs(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        """Per stored field: (shape per item, dtype)."""
        out = {f"img:{k.name}": (k.shape, np.dtype(np.uint8)) for k in self.images}
        if self.vector_dim:
            out["vec"] = ((self.vector_dim,), np.dtype(np.float32))
        return out

    def _get(self, obs, name):
        if self.single_key:
            return np.asarray(obs)
        try:
            return np.asarray(obs[name])
        except KeyError:
            raise KeyError(f"observation lacks key '{name}' (expected keys {self.keys()})") from None

    def keys(self) -> list[str]:
        return [k.name for k in self.images] + [k for k, _ in self.vector_keys]

    def encode(self, obs, batched: bool = False) -> dict[str, np.ndarray]:
        """One observation (batched=False) or a batch (leading axis) -> stored codes."""
        out = {}
        for k in self.images:
            x = self._get(obs, k.name)
            want = k.raw_ndim + (1 if batched else 0)
            if x.ndim != want:
                raise ValueError(f"image key '{k.name}': expected {want} dimensions, got shape {x.shape}")
            if k.raw_ndim == 2:
                x = x[..., None, :, :]
            if k.is_uint8:
                code = x.astype(np.uint8, copy=True)
            else:
                z = (x.astype(np.float32) - k.low) / (k.high - k.low)
                code = np.rint(np.clip(np.nan_to_num(z, nan=0.0), 0.0, 1.0) * 255.0).astype(np.uint8)
            out[f"img:{k.name}"] = code
        if self.vector_dim:
            parts = []
            for name, d in self.vector_keys:
                x = self._get(obs, name).astype(np.float32)
                x = x.reshape((x.shape[0], -1) if batched else (-1,))
                if x.shape[-1] != d:
                    raise ValueError(f"vector key '{name}': expected {d} values, got {x.shape[-1]}")
                parts.append(x)
            out["vec"] = np.concatenate(parts, axis=-1)
        return out

    # ---- torch side ---------------------------------------------------------------------------------------
    def to_torch(self, codes: dict[str, np.ndarray], device: torch.device | str) -> dict[str, torch.Tensor]:
        """Stored codes with a leading batch axis -> {"images": [float (B,C,H,W) in 0..1], "vec": (B,D)}."""
        out: dict[str, torch.Tensor | list] = {"images": []}
        for k in self.images:
            out["images"].append(torch.as_tensor(codes[f"img:{k.name}"], device=device).float().div_(255.0))
        if self.vector_dim:
            out["vec"] = torch.as_tensor(codes["vec"], device=device, dtype=torch.float32)
        return out  # type: ignore[return-value]

    def describe(self) -> dict:
        return {"images": [(k.name, k.shape, k.low, k.high, k.is_uint8) for k in self.images],
                "vector": self.vector_keys}


def batch1(codes: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k: v[None] for k, v in codes.items()}
