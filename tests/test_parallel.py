"""Seeds of the paper study run in parallel (joblib) and on a Dask cluster give the serial results."""

from __future__ import annotations

import pytest

from mc_pin.paper.study import ROWS, paper_set, run_seeds

ROW = ROWS[:1]  # the noise-free row: enough to compare backends


def _table(results):
    return [[(r["mode"], r["av_after_m"], r["identified"]) for r in result["rows"]] for result in results]


@pytest.fixture(scope="module")
def serial():
    paper = paper_set()
    return paper, run_seeds(2, paper, rows=ROW)


def test_joblib_processes_match_serial(serial):
    paper, expected = serial
    parallel = run_seeds(2, paper, jobs=2, rows=ROW)
    assert _table(parallel) == _table(expected)
    assert parallel[0]["details"] and not parallel[1]["details"]


def test_dask_local_cluster_matches_serial(serial):
    distributed = pytest.importorskip("distributed")
    paper, expected = serial
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        results = run_seeds(2, paper, scheduler=cluster.scheduler_address, rows=ROW)
    assert _table(results) == _table(expected)
