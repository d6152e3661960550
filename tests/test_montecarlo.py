"""Monte Carlo sweep machinery: seeds, failures, executors (process pool and Dask on loopback)."""

import concurrent.futures as cf
import copy

import pytest

from teleop_drake.study import montecarlo, runner
from teleop_drake.gains import GainPreset
from teleop_drake.config import load_config


def tiny(duration=0.5, gains="damped", controller="ida-pbc"):
    config = copy.deepcopy(load_config("scenario2"))
    config.controller, config.gains = controller, gains
    config.simulation.duration = duration
    return config


class Boom:
    """A 'config' whose deepcopy works but that makes simulate() raise."""

    def __init__(self):
        self.simulation = tiny().simulation


def test_same_seed_same_metrics_and_seed_matters():
    a, b, c = (runner.run_task(runner.Task("x", tiny(), seed=s)) for s in (7, 7, 8))
    assert a["ok"]
    assert b["ok"]
    assert c["ok"]
    assert a["metrics"]["mse"] == b["metrics"]["mse"]
    assert a["metrics"]["max_abs_error"] == b["metrics"]["max_abs_error"]
    assert a["true_masses"] == b["true_masses"]
    assert a["true_masses"] != c["true_masses"]  # a seed is a fresh draw of the masses


def test_failing_run_is_reported_not_fatal():
    tasks = [runner.Task("good", tiny(), seed=1), runner.Task("bad", Boom(), seed=2)]
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        records = runner.run_tasks(tasks, ex, progress=False)
    good, bad = records
    assert good["ok"]
    assert good["metrics"]["verdict"] in ("converged", "bounded", "diverged")
    assert not bad["ok"]
    assert "Traceback" in bad["error"]
    summary = montecarlo.summarize(records)
    assert summary["bad"]["failed"] == 1
    assert summary["bad"]["failed_seeds"] == [2]
    assert summary["good"]["failed"] == 0
    assert "| bad | 1 | 1 |" in montecarlo.summary_markdown(summary)


def test_worker_failure_becomes_a_record():
    class Broken(cf.Executor):
        def submit(self, fn, *args, **kwargs):
            f = cf.Future()
            f.set_exception(RuntimeError("worker lost"))
            return f

    records = runner.run_tasks([runner.Task("x", tiny(), seed=1)], Broken(), progress=False)
    assert not records[0]["ok"]
    assert "worker lost" in records[0]["error"]


def test_monte_carlo_tasks_pair_the_seeds():
    tasks = montecarlo.monte_carlo_tasks({"a": tiny(), "b": tiny()}, n_runs=3, base_seed=10)
    assert [t.seed for t in tasks] == [10, 11, 12, 10, 11, 12]
    assert [t.label for t in tasks] == ["a"] * 3 + ["b"] * 3


def test_process_pool_matches_in_process(tmp_path):
    config = tiny()
    with runner.make_executor(workers=2) as ex:
        records = montecarlo.monte_carlo({"damped": config}, n_runs=2, base_seed=5, executor=ex, progress=False)
    direct = runner.run_task(runner.Task("damped", config, seed=5))
    assert all(r["ok"] for r in records)
    assert records[0]["metrics"]["mse"] == direct["metrics"]["mse"]
    paths = montecarlo.plot_monte_carlo(records, str(tmp_path / "mc.png"))
    assert all((tmp_path / p.split("/")[-1]).stat().st_size > 0 for p in paths)


@pytest.mark.parametrize("processes", [False, True])
def test_dask_local_cluster_loopback(processes):
    import distributed  # in the test extra: a missing Dask is a failure, not a skip
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=processes, protocol="tcp",
                                  host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        # by address, as --scheduler ADDRESS does
        with runner.make_executor(scheduler=cluster.scheduler_address) as ex:
            records = montecarlo.monte_carlo({"damped": tiny()}, n_runs=2, base_seed=3, executor=ex, progress=False)
        # and with a Client object, including a failing run
        with runner.make_executor(scheduler=client) as ex:
            mixed = runner.run_tasks([runner.Task("bad", Boom(), seed=1)], ex, progress=False)
    assert [r["seed"] for r in records] == [3, 4]
    assert all(r["ok"] for r in records)
    assert records[0]["metrics"]["mse"] == runner.run_task(runner.Task("damped", tiny(), seed=3))["metrics"]["mse"]
    assert not mixed[0]["ok"]
    assert mixed[0]["error"]


def test_gains_snapshot_travels_in_memory():
    config = tiny(gains="paper")
    snap = runner.gains_snapshot(config)
    assert isinstance(snap.gains, GainPreset)
    assert snap.gains.local.damping == [-12.0]
    assert config.gains == "paper"          # the original is untouched
    a = runner.run_task(runner.Task("a", config, seed=4))
    b = runner.run_task(runner.Task("b", snap, seed=4))
    assert b["ok"], b["error"]
    assert a["metrics"]["mse"] == b["metrics"]["mse"]
    assert runner.gains_snapshot(tiny(controller="pd")).gains == "damped"  # P+d: gains unused, left as named
