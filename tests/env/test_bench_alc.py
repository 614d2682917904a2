"""`lhd bench alc --workers`: the piles spread over spawned worker processes give the records of one process, in
pile order (each pile's sequence is seeded by its index, the ALC's random positions included). The small test pile,
loadings cut to 1 s; two workers compile the solver once each (offline cache): about a minute on 2 cores."""
from lhd_taichi.alc import load_alc_config, measurements_only
from lhd_taichi.bench import main_alc, run_alc_loadings, run_alc_parallel
from lhd_taichi.config import load_env_config

CFG = measurements_only(load_env_config("env_test", {"max_duration": 1.0, "pile": {"loadings_per_pile": 1}}))


def test_workers_give_the_records_of_one_process(tmp_path):
    alc = load_alc_config("alc")
    piles = ["convex", "concave", "convex"]
    serial = run_alc_loadings(CFG, alc, piles=piles, loadings=1, seed=3, position_mode="random", progress=False,
                              pile_offset=1)
    par = run_alc_parallel(CFG, alc, piles, 1, 3, "random", workers=2, pile_offset=1, progress=False)
    assert len(serial) == 3 and par == serial
    assert [r["pile_shape"] for r in par] == ["convex", "concave", "convex"]
    # the third pile has the first's shape but its own seeds: other positions
    assert par[0]["target_y"] != par[2]["target_y"]


def test_bad_worker_counts_are_refused(capsys):
    for bad in (["--workers", "-1"], ["--piles", "0"]):
        try:
            main_alc(bad)
        except SystemExit as e:
            assert e.code == 2
        else:
            raise AssertionError(f"{bad} was accepted")
    assert "--workers must be >= 0" in capsys.readouterr().err
