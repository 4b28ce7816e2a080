"""The study pool (issue 26, hhbus_analysis.study_pool): the jobs' results in their order on any number
of workers, a progress call per job as it finishes, one pool for several rounds (compare's runs, then
its figures), a failed job raised here; and the inputs a study reads once per process
(hhbus_analysis.study_cache): the same numbers as read afresh, read again once a file changed.
No ROS.
"""
from __future__ import annotations

import math
import operator
import os
import shutil

import numpy as np
import pytest

from hhbus_analysis import study_cache
from hhbus_analysis.compare import run_variant
from hhbus_analysis.study_pool import Job, StudyPool, run_jobs
from hhbus_common.data_directory import DataDirectory
from hhbus_plant.params import load_parameters

JOBS = [Job(operator.pow, (k, 3), {}, f"cube {k}", cost=float(k % 3)) for k in range(7)]


def test_the_results_in_the_jobs_order_on_one_and_two_workers():
    seen = []
    alone = run_jobs(JOBS, workers=1)
    with StudyPool(2) as pool:
        two = pool.run(JOBS, progress=lambda job, result, seconds: seen.append((job.label, result, seconds)))
        again = pool.run([Job(os.getpid, ())] * 3)  # a second round on the same workers
    assert alone == two == [k ** 3 for k in range(7)]
    assert sorted(label for label, _, _ in seen) == sorted(job.label for job in JOBS)
    assert all(result == int(label.split()[1]) ** 3 and seconds >= 0.0 for label, result, seconds in seen)
    assert os.getpid() not in again and len(set(again)) <= 2  # the pool's own workers, not this process


def test_a_failed_job_is_raised_here():
    with pytest.raises(ZeroDivisionError):
        run_jobs([Job(operator.truediv, (1, 0), {}, "fails", 2.0), Job(operator.pow, (2, 2))], workers=2)


def test_the_cached_inputs_give_the_numbers_read_afresh(monkeypatch):
    study_cache.clear()
    cached = run_variant("fuzzy", "sort1", duration_s=20.0)
    assert study_cache.parameters() is study_cache.parameters()  # kept
    monkeypatch.setattr(study_cache, "parameters", load_parameters)
    monkeypatch.setattr(study_cache, "optimal_map", lambda data, params: None)  # make_strategy loads it
    fresh = run_variant("fuzzy", "sort1", duration_s=20.0)
    differ = [k for k in fresh.summary if k != "real_time_factor" and not (
        fresh.summary[k] == cached.summary[k] or (isinstance(fresh.summary[k], float) and math.isnan(fresh.summary[k])
                                                  and math.isnan(cached.summary[k])))]
    assert differ == []
    assert all(np.array_equal(fresh.series[k], cached.series[k], equal_nan=True) for k in fresh.series)


def test_a_changed_file_is_read_again(tmp_path):
    copy = tmp_path / "maps"
    shutil.copytree(DataDirectory.resolve(None).root, copy)
    first = study_cache.parameters(copy)
    assert study_cache.parameters(copy) is first
    assert study_cache.optimal_map(copy, first) is study_cache.optimal_map(copy, first)
    vehicle = copy / "vehicle.yaml"
    text = vehicle.read_text()
    assert "mass" in text
    vehicle.write_text(text + "\n# edited\n")
    os.utime(vehicle, ns=(os.stat(vehicle).st_atime_ns, os.stat(vehicle).st_mtime_ns + 1_000_000))
    second = study_cache.parameters(copy)
    assert second is not first and second.source_hash != first.source_hash
    assert second.vehicle == first.vehicle
    assert study_cache.optimal_map(copy, second) is None  # the map is stale against the edited parameters


def _then(i, result):
    """A follow-up of each even job: its result negated (module level: pickled by name)."""
    return [Job(operator.neg, (result,), {}, f"neg {i}")] if i % 2 == 0 else []


@pytest.mark.parametrize("workers", [1, 2])
def test_follow_up_jobs_run_as_their_job_is_in(workers):
    with StudyPool(workers) as pool:
        out = pool.run(JOBS, follow=_then)
    assert out[:len(JOBS)] == [k ** 3 for k in range(7)]
    assert sorted(out[len(JOBS):]) == sorted(-(k ** 3) for k in range(0, 7, 2))


def test_jobs_run_here_while_the_workers_start():
    """`here`: the jobs this process runs itself, while the others go to the workers; the results in the
    jobs' order all the same, and their follow-ups on the pool."""
    pids = [Job(os.getpid, (), {}, f"pid {k}", cost=float(k)) for k in range(4)]
    with StudyPool(2) as pool:
        out = pool.run(pids + JOBS, here=lambda job: job.label in ("pid 0", "cube 2"), follow=_then)
    got = out[:len(pids)]
    assert got[0] == os.getpid() and all(pid != os.getpid() for pid in got[1:])
    assert out[len(pids):len(pids) + len(JOBS)] == [k ** 3 for k in range(7)]
    assert len(out) == len(pids) + len(JOBS) + 2 + 4  # the follow-ups of jobs 0 and 2 and of the even cubes


def test_a_failed_job_here_is_raised_and_the_rest_cancelled():
    with StudyPool(2) as pool, pytest.raises(ZeroDivisionError):
        pool.run([Job(operator.truediv, (1, 0), {}, "fails"), Job(operator.pow, (2, 2))],
                 here=lambda job: job.label == "fails")
