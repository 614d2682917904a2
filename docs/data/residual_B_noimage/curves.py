"""Per-loading curves of a residual-SAC run from its TensorBoard log (issue 12's diagnostics).

    .venv/bin/python docs/data/residual_B_noimage/curves.py runs/B_residual_noimage docs/data/residual_B_noimage

Writes curves.csv (one row per loading: mass, duration, energy, failure, CPU hours, Q and the Monte-Carlo
return at the start state and on average over the loading) and curves.png (payload by loading with a running
mean of 10; Q against the Monte-Carlo return; the actor's entropy, the BC and actor losses, alpha by update).
"""
import csv
import sys
from pathlib import Path

import numpy as np

from hrl.export import read_scalars

LOADING = ["loading/mass_t", "loading/duration_s", "loading/energy_MJ", "loading/failure", "loading/fill",
           "time/cpu_h", "diag/q_start", "diag/mc_return_start", "diag/q_mean", "diag/mc_return_mean",
           "diag/q_minus_mc_mean"]
UPDATES = ["ma/entropy", "ma/loss/bc", "ma/loss/actor", "ma/alpha", "ma/loss/critic", "ma/q/mean"]


def main(run: str, out: str) -> None:
    s = read_scalars(Path(run) / "tb")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    steps = sorted(set().union(*(set(s[t][0].tolist()) for t in LOADING if t in s)))
    with open(out / "curves.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["loading", "step"] + LOADING)
        look = {t: dict(zip(s[t][0].tolist(), s[t][1].tolist())) for t in LOADING if t in s}
        rows = 0
        for st in steps:
            if st not in look["loading/mass_t"]:
                continue  # a diagnostic logged at a step without a loading record
            rows += 1
            w.writerow([rows, st] + [("%.4f" % look[t][st]) if t in look and st in look[t] else "" for t in LOADING])
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    m = s["loading/mass_t"][1]
    ax[0, 0].plot(np.arange(1, len(m) + 1), m, ".", alpha=0.5, label="per loading")
    if len(m) >= 10:
        ax[0, 0].plot(np.arange(10, len(m) + 1), np.convolve(m, np.ones(10) / 10, "valid"), label="running mean of 10")
    ax[0, 0].set(xlabel="online loading (training piles, the curriculum's lessons at 60 and 150)", ylabel="payload [t]"); ax[0, 0].legend()
    for t, lab in (("diag/q_start", "Q at the start state"), ("diag/mc_return_start", "MC return from the start"),
                   ("diag/q_mean", "Q, loading mean"), ("diag/mc_return_mean", "MC return, loading mean")):
        if t in s:
            ax[0, 1].plot(s[t][0], s[t][1], label=lab)
    ax[0, 1].set(xlabel="environment step", ylabel="return"); ax[0, 1].legend(fontsize=8)
    for t in ("ma/entropy", "ma/loss/actor"):
        if t in s:
            ax[1, 0].plot(s[t][0], s[t][1], label=t)
    ax[1, 0].set(xlabel="update"); ax[1, 0].legend(fontsize=8)
    for t in ("ma/loss/bc", "ma/alpha"):
        if t in s:
            ax[1, 1].semilogy(s[t][0], np.maximum(s[t][1], 1e-8), label=t)
    ax[1, 1].set(xlabel="update"); ax[1, 1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=90)
    print(f"{rows} loadings -> {out / 'curves.csv'}, {out / 'curves.png'}")


if __name__ == "__main__":
    main(*sys.argv[1:3])
