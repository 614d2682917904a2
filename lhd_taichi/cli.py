"""The `lhd` command line.

Subcommands are dispatched lazily to the module that owns them, so `lhd bench vehicle`
never imports Taichi and `lhd --help` is instant. Each target is "module:function"; the
function takes the remaining argv list and returns an exit code (or None for 0).
"""
from __future__ import annotations

import importlib
import sys

COMMANDS = {
    "demo": ("lhd_taichi.demo:main", "run the loading demo on the built-in default pile"),
    "train": ("hrl.cli:train_main", "train a controller from a config (resumable)"),
    "eval": ("hrl.cli:eval_main", "evaluate a controller with the paper's protocol"),
    "export": ("hrl.export:main", "ship a trained run as a small model directory (models/NAME)"),
    "compare": ("hrl.compare:main", "controllers' evaluations side by side (table and figures)"),
    "tune-alc": ("lhd_taichi.alc_tuning:main", "tune the admittance controller in simulation"),
    "view": ("lhd_taichi.viewer:main", "view a recording (interactive Open3D window, or MP4/PLY offscreen)"),
    "soil": ("soil_mpm.cli:main", "soil studies: collapse | repose | blade | hydrostatic against references"),
}
BENCHES = {
    "soil": ("soil_mpm.bench:main", "MPM soil throughput with a digging tool"),
    "vehicle": ("vehicle.bench:main", "PyBullet loader physics steps per second"),
    "env": ("lhd_taichi.bench:main_env", "coupled environment control steps per second"),
    "alc": ("lhd_taichi.bench:main_alc", "admittance controller loading metrics"),
    "host": ("lhd_common.host:main", "what this machine's cores deliver now (a fixed loop on one core, then on all)"),
}


def _limit_blas_threads() -> None:
    """numpy's OpenBLAS to LHD_BLAS_THREADS threads (default 1). Its matrices here are tiny (hull tests, poses), so
    more threads gain nothing, and its idle worker threads spin (py-spy/perf, 18 Dec: blas_thread_server took
    5 % of a soil benchmark's samples) on the core that a second job or worker needs."""
    import os
    n = os.environ.get("LHD_BLAS_THREADS", "1")
    if not n.isdigit() or int(n) < 1:
        raise SystemExit(f"lhd: LHD_BLAS_THREADS must be a whole number >= 1, got {n!r}")
    from threadpoolctl import threadpool_limits
    threadpool_limits(limits=int(n), user_api="blas")


def _call(target: str, argv: list[str]) -> int:
    mod_name, fn_name = target.split(":")
    _limit_blas_threads()
    try:
        mod = importlib.import_module(mod_name)
        fn = getattr(mod, fn_name)
    except (ImportError, AttributeError) as e:
        print(f"lhd: this command is not available yet ({target}: {e})", file=sys.stderr)
        return 2
    rc = fn(argv)
    return 0 if rc is None else int(rc)


def _usage() -> str:
    lines = ["usage: lhd COMMAND [options]", "", "commands:"]
    lines += [f"  {k:<10} {v[1]}" for k, v in COMMANDS.items()]
    lines += ["  bench NAME  benchmarks printing one JSON line:"]
    lines += [f"    {k:<9} {v[1]}" for k, v in BENCHES.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    cmd, rest = argv[0], argv[1:]
    if cmd == "bench":
        if not rest or rest[0] not in BENCHES:
            print(_usage(), file=sys.stderr)
            return 2
        return _call(BENCHES[rest[0]][0], rest[1:])
    if cmd not in COMMANDS:
        print(f"lhd: unknown command '{cmd}'\n\n{_usage()}", file=sys.stderr)
        return 2
    return _call(COMMANDS[cmd][0], rest)


if __name__ == "__main__":
    raise SystemExit(main())
