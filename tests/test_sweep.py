"""Sweeps: the design (grid product, seeded random points in range), the fields set in the configs,
bad input refused in one line naming the field before any run, a small sweep end to end that a rerun
reuses entirely, and the certificate's verdict following the swept delay bound."""

import csv
import os

import pytest

from teleop_drake.cli import main
from teleop_drake.errors import ConfigError
from teleop_drake.study.sweep import (SweepField, SweepSpec, certificate_verdict, check_spec, design_points,
                                      point_configs, sweep_tasks)


def _write(path, text):
    path.write_text(text)
    return str(path)


def test_a_grid_is_the_product_of_the_values_in_file_order():
    spec = SweepSpec(fields=[SweepField("delay.h", [0.4, 0.8]), SweepField("arm.m1", [0.1, 0.11, 0.12])])
    points = design_points(spec)
    assert len(points) == 6
    assert points[:3] == [{"delay.h": 0.4, "arm.m1": v} for v in (0.1, 0.11, 0.12)]


def test_a_random_design_is_seeded_and_inside_its_ranges():
    spec = SweepSpec(design="random", points=50, design_seed=3,
                     fields=[SweepField("delay.mu", low=0.1, high=0.9), SweepField("arm.m2", low=0.05, high=0.5, log=True)])
    check_spec(spec)
    points = design_points(spec)
    assert points == design_points(spec) and len(points) == 50
    assert all(0.1 <= p["delay.mu"] <= 0.9 and 0.05 <= p["arm.m2"] <= 0.5 for p in points)
    other = SweepSpec(**{**spec.__dict__, "design_seed": 4})
    assert design_points(other) != points


def test_the_swept_values_are_in_the_point_configs():
    spec = SweepSpec(duration=2.0, draws=3, fields=[SweepField("delay.h", [0.5]), SweepField("gains.damping", [-40.0]),
                                                   SweepField("arm.mass_uncertainty", [0.05])])
    (point, config), = point_configs(spec)
    assert config.forward_delay.h == config.backward_delay.h == 0.5
    assert config.gains.local.damping == config.gains.remote.damping == [-40.0]
    assert config.arm.mass_uncertainty == 0.05 and config.simulation.duration == 2.0
    tasks = sweep_tasks(spec, [(point, config)])
    assert [t.seed for t in tasks] == [1000, 1001, 1002] and tasks[0].fields == point


@pytest.mark.parametrize("body, field", [
    ("fields:\n  - name: forward_delay.hh\n    values: [0.5]\n", "fields[0].name"),
    ("fields:\n  - name: controller\n    values: [1]\n", "fields[0].name"),
    ("fields:\n  - name: delay.h\n    values: []\n", "fields[0].values"),
    ("fields:\n  - name: delay.h\n    values: [0.5, -1.0]\n", "fields[0]"),
    ("fields:\n  - name: delay.mu\n    values: [0.5]\n  - name: arm.m1\n    values: [-1.0]\n", "fields[1]"),
    ("design: latin\nfields:\n  - name: delay.h\n    values: [0.5]\n", "design"),
    ("design: random\npoints: 4\nfields:\n  - name: delay.h\n    values: [0.5]\n", "fields[0].low"),
    ("draws: 0\nfields:\n  - name: delay.h\n    values: [0.5]\n", "draws"),
    ("fields: []\n", "fields"),
    ("scenario: no-such-scenario\nfields:\n  - name: delay.h\n    values: [0.5]\n", "scenario"),
    ("fields:\n  - name: delay.h\n    valuez: [0.5]\n", "sweep"),
])
def test_bad_input_is_one_line_naming_the_field_before_any_run(tmp_path, capsys, body, field):
    path = _write(tmp_path / "s.yaml", "duration: 1.0\n" + body)
    out = tmp_path / "out"
    assert main(["sweep", path, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"teleop-drake: error: {field}"), err
    assert not out.exists()                                   # refused before any output or run


def test_a_small_sweep_runs_and_a_rerun_reuses_every_draw(tmp_path, capsys):
    path = _write(tmp_path / "s.yaml", "scenario: scenario2\nduration: 1.0\ndraws: 2\nfields:\n"
                                       "  - name: delay.h\n    values: [0.3, 0.6]\n")
    out = tmp_path / "out"
    assert main(["sweep", path, "--out", str(out), "--workers", "1"]) == 0
    first = capsys.readouterr().out
    assert "0 of 4 draws reused" in first and "4 to simulate" in first
    with open(out / "draws.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert sorted(float(r["field:delay.h"]) for r in rows) == [0.3, 0.3, 0.6, 0.6]
    assert {r["seed"] for r in rows} == {"1000", "1001"} and all(r["status"] == "complete" for r in rows)
    summary = (out / "summary.csv").read_text()
    assert os.path.isfile(out / "figures" / "sweep_delay_h.png")
    assert main(["sweep", path, "--out", str(out), "--workers", "1"]) == 0
    assert "4 of 4 draws reused" in (again := capsys.readouterr().out) and "0 to simulate" in again
    assert (out / "summary.csv").read_text() == summary       # the same summary from the stored draws


def test_the_certificate_verdict_follows_the_swept_delay_bound():
    spec = SweepSpec(fields=[SweepField("delay.h", [0.4, 3.0])])
    (_, short), (_, long) = point_configs(spec)
    assert certificate_verdict(short)["certified"] is True       # the certified-robust set's delay range
    assert certificate_verdict(long)["certified"] is False       # far beyond it
    pd_spec = SweepSpec(controller="pd", fields=[SweepField("delay.h", [0.4])])
    (_, pd), = point_configs(pd_spec)
    assert certificate_verdict(pd)["verdict"] == "n/a"


def test_check_spec_names_a_field_swept_twice():
    with pytest.raises(ConfigError, match=r"^fields\[1\]\.name"):
        check_spec(SweepSpec(fields=[SweepField("delay.h", [0.4]), SweepField("delay.h", [0.5])]))
