"""The `lhd` dispatcher: numpy's OpenBLAS is held to LHD_BLAS_THREADS threads (default 1) for every command, and a bad
value is refused by name before the command runs."""
import os

import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from lhd_taichi.cli import main


def _blas_threads() -> list[int]:
    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


def test_commands_run_with_one_blas_thread(monkeypatch, capsys):
    with threadpool_limits(limits=2, user_api="blas"):  # whatever the process had before
        monkeypatch.delenv("LHD_BLAS_THREADS", raising=False)
        with pytest.raises(SystemExit) as e:  # argparse's --help exits 0 after the dispatcher set the limit
            main(["bench", "vehicle", "--help"])
        assert e.value.code == 0
        assert _blas_threads() and set(_blas_threads()) == {1}
        if (os.cpu_count() or 1) < 2:
            return  # OpenBLAS caps its threads at the cores
        monkeypatch.setenv("LHD_BLAS_THREADS", "2")
        with pytest.raises(SystemExit):
            main(["bench", "vehicle", "--help"])
        assert set(_blas_threads()) == {2}


def test_a_bad_blas_thread_count_is_refused(monkeypatch):
    monkeypatch.setenv("LHD_BLAS_THREADS", "zero")
    with pytest.raises(SystemExit, match="LHD_BLAS_THREADS must be a whole number >= 1, got 'zero'"):
        main(["bench", "vehicle", "--help"])
