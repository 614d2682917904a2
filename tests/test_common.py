"""The shared config loader and drift geometry."""
import os
from dataclasses import dataclass, field

import numpy as np
import pytest

from lhd_common import ConfigError, DriftGeometry, load_config, load_drift


def test_drift_loads_from_configs_and_matches_paper():
    d = load_drift()
    assert d.width == 9.0 and d.height == 4.5
    # the roof arc passes through the wall tops and the crown
    assert np.isclose(d.roof_z(0.0), d.height)
    assert np.isclose(d.roof_z(d.half_width), d.wall_height)
    assert d.contains(1.0, 0.0, 4.4) and not d.contains(1.0, 4.4, 4.4)
    assert not d.contains(1.0, 4.6, 1.0) and not d.contains(1.0, 0.0, -0.1)


def test_drift_mesh_normals_point_inwards():
    d = load_drift()
    v, t = d.mesh(n_arc=8)
    n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    centroids = v[t].mean(axis=1)
    inner = np.array([d.length / 2, 0.0, d.height / 2])
    # the inward direction from a wall towards the centre line
    to_inside = inner - centroids
    to_inside[:, 0] = np.where(centroids[:, 0] >= d.length - 1e-9, to_inside[:, 0], 0.0)
    assert np.all(np.einsum("ij,ij->i", n, to_inside) > 0)


def test_unknown_key_is_named():
    with pytest.raises(ConfigError, match="widht"):
        load_drift({"widht": 9.0})


def test_ill_typed_value_is_named():
    with pytest.raises(ConfigError, match="width"):
        load_drift({"width": "wide"})


def test_impossible_value_is_a_clear_error():
    with pytest.raises(ConfigError, match="wall_height"):
        load_drift({"wall_height": 5.0})
    with pytest.raises(ConfigError, match="finite"):
        load_drift({"width": float("nan")})


@dataclass
class _Inner:
    a: float = 1.0


@dataclass
class _Outer:
    inner: _Inner = field(default_factory=_Inner)
    names: list[str] = field(default_factory=lambda: ["x"])


def test_nested_dataclass_and_overrides():
    cfg = load_config(_Outer, {"inner": {"a": 2.5}}, overrides={"names": ["p", "q"]})
    assert isinstance(cfg.inner, _Inner) and cfg.inner.a == 2.5 and cfg.names == ["p", "q"]
    with pytest.raises(ConfigError, match="inner.b") as e:
        load_config(_Outer, {"inner": {"b": 1.0}})
    # one line, with the keys that are valid at that level
    assert "\n" not in str(e.value) and str(e.value).endswith("(valid keys there: a)")
    with pytest.raises(ConfigError, match=r"valid keys there: inner, names\)$"):
        load_config(_Outer, {"innr": {"a": 1.0}})


def test_command_line_overrides_parse_to_nested_typed_dict():
    from lhd_common.config import parse_overrides
    assert parse_overrides(["a.b=1", "a.c=0.5", "d=[1, 2]", "e=text"]) == {"a": {"b": 1, "c": 0.5}, "d": [1, 2], "e": "text"}
    with pytest.raises(ConfigError, match="key=value"):
        parse_overrides(["novalue"])
    with pytest.raises(ConfigError, match="already set"):
        parse_overrides(["a=1", "a.b=2"])


def test_box_part_bevel_needs_a_unit_normal_and_four_finite_values():
    from lhd_common.geometry import BoxPart
    BoxPart((0, 0, 0), (1, 1, 1), clip=(0.0, 0.0, -1.0, 0.0))
    for bad in ((0.0, 0.0, 2.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, 1.0, float("nan"))):
        with pytest.raises(ValueError, match="clip"):
            BoxPart((0, 0, 0), (1, 1, 1), clip=bad, name="lip")


def test_host_probe_times_the_loop_alone_and_on_every_core(monkeypatch):
    from lhd_common import host
    # the arithmetic: medians over the rounds; the slowest of the k processes counts
    calls = []

    def fake_loops(k, n):
        calls.append(k)
        return [0.1] if k == 1 else [0.15, 0.2][:k] + [0.1] * (k - 2)

    monkeypatch.setattr(host, "_cpus", lambda: 2)
    monkeypatch.setattr(host, "_loops", fake_loops)
    r = host.probe(rounds=3)
    assert calls == [1, 2] * 3
    assert r == {"cores": 2, "loop_ms_one": 100.0, "loop_ms_all": 200.0, "core_scaling": 1.0}
    with pytest.raises(ValueError, match="rounds"):
        host.probe(rounds=0)


def test_host_probe_runs_real_loops():
    from lhd_common import host
    r = host.probe(rounds=3, n=500_000)
    assert r["cores"] == (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count())
    assert 0 < r["loop_ms_one"] < 5000 and r["loop_ms_all"] > 0
    # k processes at once give at most k cores' worth; the bound is loose because the suite's other worker may load a
    # core during the one-core loops and not during the others
    assert 0 < r["core_scaling"] <= r["cores"] * 2


def test_lhd_bench_host_prints_the_probe_and_refuses_zero_rounds(capsys):
    import json
    from lhd_taichi.cli import main
    assert main(["bench", "host", "--rounds", "1"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["bench"] == "host" and out["loop_ms_one"] > 0 and out["core_scaling"] > 0
    with pytest.raises(SystemExit) as e:
        main(["bench", "host", "--rounds", "0"])
    assert e.value.code == 2 and "--rounds must be >= 1" in capsys.readouterr().err
