"""The blow-up reproducers of docs/soil_mpm.md ("Known defects") as regression tests: seeded loadings of the
evaluation protocol that once ended in a soil blow-up must now run through."""

from hrl.config import load_eval_config
from hrl.evaluate import EvalSession, protocol_plan


def _run(sequence: int, loadings: int, tmp_path, soil_overrides: dict | None = None) -> list[dict]:
    ov = {"ma": "alc:configs/alc_tuned_23dec.yaml", "positions": "random", "out_dir": str(tmp_path),
          "progress": False}
    if soil_overrides:
        ov["env"] = {"kwargs": {"overrides": {"soil_overrides": soil_overrides}}}
    cfg = load_eval_config("configs/eval.yaml", ov)
    item = protocol_plan(cfg)[sequence]
    session = EvalSession(cfg)
    try:
        recs = []
        for rec in session.run(item):
            recs.append(rec)
            if len(recs) == loadings:
                break
        return recs
    finally:
        session.close()


def test_the_cfl_0p7_blowup_of_sequence_36_runs_through(tmp_path):
    """The 23 Dec ALC's 953-loading protocol on the CFL 0.7 world, sequence 36 (convex pile): its third loading
    (index 722) blew up 5.6 s in (grid speed 30 m/s) before the moduli of dilated rock were scaled by 1/J
    (`material.loose_softening`). Measured: with it off this run ends that loading as a soil error, after 9 859.1 and
    10 975.6 kg in the first two, the recorded evaluation's masses to the bit (re-measured 24 Dec); with it on all
    three load. Since the seventh sitting's rounding changes (factored transfers, projector return) the loading no
    longer blows up with it off either (eighth sitting, 24 Dec, at sleep.v_wake 0.05 and 0.2: 9 882.8 / 10 975.6 /
    8 956.3 and 10 120.4 / 10 690.6 / 8 409.9 kg, no error): the test still runs the once-failing loadings, it no
    longer isolates the fix (docs/soil_mpm.md, "Known defects")."""
    recs = _run(36, 3, tmp_path, {"resolution": {"cfl": 0.7}})  # the world of the blow-up (the presets' 0.8 since 24 Dec)
    assert [r["index"] for r in recs] == [720, 721, 722]
    assert not any(r["sim_error"] for r in recs), [r.get("sim_error_message") for r in recs]
    assert all(r["mass"] > 5000.0 for r in recs)
