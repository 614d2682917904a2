"""`lhd compare NAME=EVAL_DIR ... --out DIR [--baseline NAME]`: several controllers' evaluations side by side.

Reads each `lhd eval` output directory's per-loading records (loadings.jsonl) and writes to DIR:
`table.md` (the paper's columns for all loadings as mean ± standard deviation (standard error of the mean),
plus energy per tonne, completed-loading means and the number of loadings; the paper's rows beside it; the
results per initial pile; with `--baseline`, each controller's paired differences from the baseline at the
same loadings: evaluations of one protocol share piles, seeds and targets, so loading i of one controller and
loading i of another start from the same pile and aim at the same place unless the positions are the
controllers' own), `table.json` (the same figures), `mass_scatter.png` (loaded mass vs
duration and vs energy, one colour per controller), `mass_by_sequence.png` (mass per position in the
sequence of consecutive loadings) and `positions_per_pile.png` (the chosen dig positions per initial pile).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from hrl.evaluate import _arrays, _read_records

# The paper's table (Backman et al., 953 loadings each; ../shared/reference/scenario.md)
PAPER = {"A": ("13.2 ± 1.8", "0.87 ± 0.15", "1.10 ± 0.5", "0.01 ± 0.15", "1 %"),
         "B": ("13.1 ± 2.3", "0.80 ± 0.16", "1.12 ± 0.26", "0.11 ± 0.20", "1 %"),
         "C": ("14.0 ± 2.0", "0.73 ± 0.20", "1.55 ± 0.75", "0.08 ± 0.23", "7 %")}


def _sim_error(r: dict, max_duration: float = 48.0) -> bool:
    """A simulator failure; records written before `sim_error` existed: truncated before the time limit."""
    if "sim_error" in r:
        return bool(r["sim_error"])
    return bool(r.get("truncated")) and float(r["duration"]) < max_duration - 0.1


def load(named: list[tuple[str, Path]]) -> dict[str, list[dict]]:
    out = {}
    for name, d in named:
        recs = _read_records(Path(d) / "loadings.jsonl")
        if not recs:
            raise FileNotFoundError(f"{d}: no loadings.jsonl records (run `lhd eval ... --out {d}` first)")
        out[name] = recs
    return out


def _se(v: np.ndarray) -> float:
    """Standard error of the mean (nan below two values)."""
    return float(v.std(ddof=1) / np.sqrt(v.size)) if v.size > 1 else float("nan")


def table(data: dict[str, list[dict]], paper: bool = True) -> str:
    def ms(v):
        return f"{v.mean():.2f} ± {v.std():.2f} ({_se(v):.2f})" if v.size else "–"
    head = ["controller", "n", "mass [t]", "productivity [t/s]", "energy [MJ]", "energy / mass [MJ/t]",
            "position error [m]", "failures (of them simulator errors)", "mass, completed [t]"]
    md = ["Mean ± standard deviation over loadings (standard error of the mean); failures ± their standard "
          "error (binomial).", "",
          "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, recs in data.items():
        a = _arrays(recs)
        ok = ~a["failure"]
        e_per_t = a["energy_MJ"].sum() / max(a["mass_t"].sum(), 1e-9)
        fr = float(a["failure"].mean())
        md.append("| " + " | ".join([name, str(len(recs)), ms(a["mass_t"]), ms(a["productivity_tps"]),
                                     ms(a["energy_MJ"]), f"{e_per_t:.3f}", ms(a["position_error_m"]),
                                     f"{100 * fr:.1f} ± {100 * np.sqrt(fr * (1 - fr) / len(recs)):.1f} % "
                                     f"({int(a['failure'].sum())}; {sum(_sim_error(r) for r in recs)})",
                                     ms(a["mass_t"][ok])]) + " |")
    if paper:
        md += ["", "The paper (953 loadings each, AGX Dynamics):", "",
               "| controller | mass [t] | productivity [t/s] | energy [MJ] | position error [m] | failures |",
               "|---|---|---|---|---|---|"]
        md += [f"| {k} (paper) | " + " | ".join(v) + " |" for k, v in PAPER.items()]
    return "\n".join(md) + "\n"


def per_pile(data: dict[str, list[dict]]) -> str:
    """Mass, productivity, energy and failures per initial pile and controller (mean (standard error))."""
    piles = list(dict.fromkeys(r["pile"] for recs in data.values() for r in recs))
    md = ["| controller | pile | n | mass [t] | productivity [t/s] | energy [MJ] | failures |", "|---|---|---|---|---|---|---|"]
    for name, recs in data.items():
        for p in piles:
            sub = [r for r in recs if r["pile"] == p]
            if not sub:
                continue
            a = _arrays(sub)
            md.append(f"| {name} | {p} | {len(sub)} | " + " | ".join(
                f"{a[k].mean():.2f} ({_se(a[k]):.2f})" for k in ("mass_t", "productivity_tps", "energy_MJ"))
                + f" | {int(a['failure'].sum())} |")
    return "\n".join(md) + "\n"


def paired_differences(data: dict[str, list[dict]], baseline: str) -> dict[str, dict]:
    """Each controller minus `baseline`, loading by loading, over the loadings both hold with the same index, pile
    and target (mean difference and its standard error; `n_pairs` of `n_common` indices had the same target)."""
    base = {r["index"]: r for r in data[baseline]}
    out = {}
    for name, recs in data.items():
        if name == baseline:
            continue
        common = [(base[r["index"]], r) for r in recs if r["index"] in base]
        pairs = [(b, r) for b, r in common if b["pile"] == r["pile"] and abs(b["target_y"] - r["target_y"]) < 1e-9]
        res = {"n_common": len(common), "n_pairs": len(pairs)}
        if pairs:
            a0, a1 = _arrays([b for b, _ in pairs]), _arrays([r for _, r in pairs])
            for k in ("mass_t", "productivity_tps", "energy_MJ", "duration_s"):
                d = a1[k] - a0[k]
                res[k] = {"mean": float(d.mean()), "se": _se(d)}
            res["failures"] = {"baseline": int(a0["failure"].sum()), "controller": int(a1["failure"].sum())}
        out[name] = res
    return out


def paired_table(diffs: dict[str, dict], baseline: str) -> str:
    md = [f"Paired differences from {baseline} (controller − {baseline}, the same loadings: same pile, seeds and "
          "target; mean ± standard error of the difference):", "",
          "| controller | pairs | Δ mass [t] | Δ productivity [t/s] | Δ energy [MJ] | Δ duration [s] | failures (controller; "
          f"{baseline}) |", "|---|---|---|---|---|---|---|"]
    for name, r in diffs.items():
        if not r["n_pairs"]:
            md.append(f"| {name} | 0 of {r['n_common']} (other targets) | – | – | – | – | – |")
            continue
        md.append(f"| {name} | {r['n_pairs']} of {r['n_common']} | " + " | ".join(
            f"{r[k]['mean']:+.3f} ± {r[k]['se']:.3f}" for k in ("mass_t", "productivity_tps", "energy_MJ", "duration_s"))
            + f" | {r['failures']['controller']}; {r['failures']['baseline']} |")
    return "\n".join(md) + "\n"


def summary(data: dict[str, list[dict]]) -> dict[str, dict]:
    out = {}
    for name, recs in data.items():
        a = _arrays(recs)
        row = {"n": len(recs), "failures": int(a["failure"].sum()), "sim_errors": int(sum(_sim_error(r) for r in recs)),
               "energy_per_tonne_MJ": float(a["energy_MJ"].sum() / max(a["mass_t"].sum(), 1e-9))}
        for k in ("mass_t", "productivity_tps", "energy_MJ", "position_error_m", "duration_s"):
            row[k] = {"mean": float(a[k].mean()), "std": float(a[k].std()), "se": _se(a[k])}
        out[name] = row
    return out


def figures(data: dict[str, list[dict]], out: Path, loadings_per_pile: int, yrange=(-2.5, 2.5)) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    paths = []
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    for name, recs in data.items():
        a = _arrays(recs)
        for axis, key in ((ax[0], "duration_s"), (ax[1], "energy_MJ")):
            sc = axis.scatter(a[key][~a["failure"]], a["mass_t"][~a["failure"]], s=14, alpha=0.7, label=name)
            if a["failure"].any():
                axis.scatter(a[key][a["failure"]], a["mass_t"][a["failure"]], s=30, marker="x",
                             color=sc.get_facecolor()[0])
    ax[0].set_xlabel("Duration [s]"); ax[1].set_xlabel("Energy [MJ]")
    for axis in ax:
        axis.set_ylabel("Loaded mass [t]"); axis.grid(alpha=0.3)
    ax[0].legend(title="x: failed")
    fig.tight_layout(); paths.append(out / "mass_scatter.png"); fig.savefig(paths[-1], dpi=110); plt.close(fig)

    fig, axis = plt.subplots(figsize=(9, 4))
    n = len(data)
    width = 0.8 / n
    for i, (name, recs) in enumerate(data.items()):
        a = _arrays(recs)
        pos = np.array([r["position_in_sequence"] for r in recs])
        groups = [a["mass_t"][pos == k] for k in range(1, loadings_per_pile + 1)]
        bp = axis.boxplot([g if g.size else np.array([np.nan]) for g in groups], widths=width * 0.9,
                          positions=[k - 0.4 + width * (i + 0.5) for k in range(1, loadings_per_pile + 1)],
                          patch_artist=True, manage_ticks=False)
        for patch in bp["boxes"]:
            patch.set_facecolor(f"C{i}"); patch.set_alpha(0.6)
        axis.plot([], [], color=f"C{i}", lw=6, alpha=0.6, label=name)
    axis.set_xticks(range(1, loadings_per_pile + 1))
    axis.set_xlabel("Loading in the sequence from one pile"); axis.set_ylabel("Loaded mass [t]")
    axis.legend(); axis.grid(alpha=0.3)
    fig.tight_layout(); paths.append(out / "mass_by_sequence.png"); fig.savefig(paths[-1], dpi=110); plt.close(fig)

    piles = list(dict.fromkeys(r["pile"] for recs in data.values() for r in recs))
    fig, axes = plt.subplots(1, len(piles), figsize=(3.2 * len(piles), 3.2), sharey=True, squeeze=False)
    bins = np.linspace(yrange[0], yrange[1], 11)
    for axis, p in zip(axes[0], piles):
        for i, (name, recs) in enumerate(data.items()):
            ys = [r["target_y"] for r in recs if r["pile"] == p]
            axis.hist(ys, bins=bins, histtype="step", lw=1.8, color=f"C{i}", label=name)
        axis.set_title(p.replace("_", "-")); axis.set_xlabel("dig position y [m]")
    axes[0][0].set_ylabel("loadings"); axes[0][-1].legend(fontsize=8)
    fig.tight_layout(); paths.append(out / "positions_per_pile.png"); fig.savefig(paths[-1], dpi=110); plt.close(fig)
    return paths


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="lhd compare", description=__doc__.split("\n\n")[0])
    p.add_argument("evals", nargs="+", help="NAME=EVAL_DIR, e.g. A=runs/eval_A")
    p.add_argument("--out", required=True)
    p.add_argument("--no-paper", action="store_true", help="leave the paper's rows out of table.md")
    p.add_argument("--baseline", default=None, help="NAME of the controller the others are paired against")
    a = p.parse_args(argv)
    named = []
    for item in a.evals:
        name, sep, d = item.partition("=")
        if not sep or not name or not d:
            print(f"lhd compare: '{item}' is not NAME=EVAL_DIR", file=sys.stderr)
            return 2
        named.append((name, Path(d)))
    names = [n for n, _ in named]
    if len(set(names)) != len(names):
        print(f"lhd compare: controller names must differ, got {names}", file=sys.stderr)
        return 2
    if a.baseline is not None and a.baseline not in names:
        print(f"lhd compare: --baseline {a.baseline!r} is none of the controllers {names}", file=sys.stderr)
        return 2
    try:
        data = load(named)
    except FileNotFoundError as e:
        print(f"lhd compare: {e}", file=sys.stderr)
        return 2
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    md = table(data, paper=not a.no_paper) + "\nPer initial pile (mean (standard error)):\n\n" + per_pile(data)
    result = {"controllers": summary(data)}
    if a.baseline is not None:
        diffs = paired_differences(data, a.baseline)
        md += "\n" + paired_table(diffs, a.baseline)
        result["paired"] = {"baseline": a.baseline, "differences": diffs}
    (out / "table.md").write_text(md)
    (out / "table.json").write_text(json.dumps(result, indent=1))
    lpp = max(r["position_in_sequence"] for recs in data.values() for r in recs)
    figures(data, out, lpp)
    print(md)
    print(json.dumps({"out": str(out), "controllers": list(data)}))
    return 0
