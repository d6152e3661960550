"""A study whose runs fail for a reason other than divergence (a worker error) never exits 0."""

import concurrent.futures as cf
import contextlib
import itertools

from teleop_drake.cli import main
from teleop_drake.errors import EXIT_RUNS_FAILED
from teleop_drake.study import pipeline


def _inject_failure(monkeypatch, fail):
    """Run the study's tasks in threads of this process, with ``simulate`` raising for ``fail(config)``."""
    import teleop_drake.simulate as simulate_module

    real = simulate_module.simulate

    def simulate(config, *args, **kwargs):
        if fail(config):
            raise AttributeError("'SimulatorConfig' object has no attribute 'publish_every_time_step'")
        return real(config, *args, **kwargs)

    @contextlib.contextmanager
    def threads(scheduler=None, workers=None, recycle=None):
        with cf.ThreadPoolExecutor(max_workers=1) as ex:
            yield ex

    monkeypatch.setattr(simulate_module, "simulate", simulate)
    monkeypatch.setattr(pipeline, "make_executor", threads)


def test_reproduce_with_every_run_failed_exits_nonzero(tmp_path, monkeypatch, capsys):
    """Every run raising in its worker (the failure seen with an incompatible Drake): the report is
    still written, the command exits 5 and its last line says how many runs failed."""
    _inject_failure(monkeypatch, lambda config: True)
    code = main(["reproduce", "--quick", "--runs", "1", "--no-replays", "--quiet", "--out", str(tmp_path / "rq")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_RUNS_FAILED
    assert "Monte Carlo draws failed" in err[-1] and "worker errors, not divergence" in err[-1]
    assert (tmp_path / "rq" / "REPORT.md").is_file()


def test_monte_carlo_with_one_failed_draw_exits_nonzero(tmp_path, monkeypatch, capsys):
    """One Monte Carlo draw failing among draws that ran is enough for exit 5 (and a diverging draw,
    the paper's gains', is a result, not a failure: without the injected error the same call exits 0)."""
    from teleop_drake.study.cli import part_main

    calls = itertools.count()
    _inject_failure(monkeypatch, lambda config: next(calls) == 0)
    argv = ["--out", str(tmp_path / "mc"), "--quick", "--runs", "1", "--mc-duration", "2", "--quiet"]
    code = part_main(("montecarlo",), argv=argv, prog="analysis/montecarlo.py")
    out, err = capsys.readouterr()
    assert code == EXIT_RUNS_FAILED
    assert "0 study runs and" in err.strip().splitlines()[-1]
    assert sum(line.endswith(" 1 failed") for line in out.splitlines()) == 1
    _inject_failure(monkeypatch, lambda config: False)
    assert part_main(("montecarlo",), argv=argv[:1] + [str(tmp_path / "mc2")] + argv[2:],
                     prog="analysis/montecarlo.py") == 0
