"""``teleop-drake sweep FILE --out DIR``: a parameter sweep (grid or random design over config fields),
each point a Monte Carlo of the file's ``draws``, on the local pool or a Dask scheduler.

Writes into ``DIR``: ``draws.csv`` / ``draws.jsonl`` / ``configs/`` (every draw, stored as it
finishes: a rerun into ``DIR`` computes only the missing draws and says how many it reused),
``summary.csv`` and ``SUMMARY.md`` (one row per point: convergence fraction, MSE quantiles, the
certificate's verdict with ``--certificate``), ``figures/sweep_<field>.png`` (one per swept field),
``certificates.json`` and ``sweep.yaml`` (the file as read).  docs/studies.md describes the file.
"""

import json
import os
import sys
import time

from .. import outputs
from ..errors import EXIT_INTERRUPTED, EXIT_OK, EXIT_RUNS_FAILED

CERTIFICATES_FILE = "certificates.json"


def _certificates(out_dir: str, points: list, strength: str, progress: bool) -> dict:
    """The certificate's verdict per point label, computed in this process and cached in
    ``certificates.json`` by config hash, strength and code fingerprint (a rerun does not solve them again)."""
    from .store import code_fingerprint, config_hash
    from .sweep import certificate_verdict, point_label

    path = os.path.join(out_dir, CERTIFICATES_FILE)
    try:
        with open(path) as f:
            cache = json.load(f)
    except (OSError, ValueError):
        cache = {}
    verdicts = {}
    for k, (point, config) in enumerate(points):
        key = f"{config_hash(config)}|{strength}|{code_fingerprint()}"
        if key not in cache:
            if progress:
                print(f"sweep: certificate {k + 1}/{len(points)} ({point_label(point)})", flush=True)
            cache[key] = certificate_verdict(config, strength)
            outputs.write_json(path, cache)
        verdicts[point_label(point)] = cache[key]
    return verdicts


def run_sweep(path: str, out_dir: str, scheduler=None, workers: int | None = None, recycle=None,
              fresh: bool = False, certificate: bool | None = None, progress: bool = True,
              formats=("png",)) -> dict:
    """Run the sweep file ``path`` into ``out_dir`` (module docstring); returns the outcome: ``rows``,
    ``records``, ``reused``, ``status`` (complete | interrupted), ``paths``.  Every input is checked
    (ConfigError naming the field) before any run starts.  ``certificate`` overrides the file's flag."""
    from ..workers import RECYCLE_TASKS
    from .pipeline import clear_draws, git_info
    from .runner import Interrupted, make_executor
    from .store import DrawStore, csv_columns, run_stored
    from .sweep import load_sweep, point_configs, sweep_tasks
    from .sweep_report import plot_field, point_rows, rows_csv, rows_markdown

    spec = load_sweep(path)
    points = point_configs(spec)
    tasks = sweep_tasks(spec, points)
    fields = [f.name for f in spec.fields]
    judge = spec.certificate if certificate is None else certificate
    git = git_info()
    t0 = time.perf_counter()
    with outputs.open_output_dir(out_dir) as out:
        if fresh:
            clear_draws(out.path)
        with open(path, encoding="utf-8") as f:
            outputs.write_text(os.path.join(out.path, "sweep.yaml"), f.read())
        from ..config import arm_dof

        status = "complete"
        with DrawStore(out.path, csv_columns(arm_dof(points[0][1].arm), fields)) as store:
            if progress:
                print(f"sweep: {len(points)} points × {spec.draws} draws = {len(tasks)} runs "
                      f"({'Dask scheduler ' + str(scheduler) if scheduler else 'local process pool'})", flush=True)
            try:
                with make_executor(scheduler, workers, RECYCLE_TASKS if recycle is None else recycle) as ex:
                    records, reused = run_stored(tasks, store, ex, progress=progress, desc="sweep",
                                                 announce=lambda k, m: progress and print(
                                                     f"sweep: {k} of {len(tasks)} draws reused from {out.path}, "
                                                     f"{m} to simulate", flush=True))
            except Interrupted as stop:
                records, status, reused = stop.records, "interrupted", stop.reused
        if progress and status != "complete":
            left = sum(bool(r.get("interrupted")) for r in records)
            print(f"sweep: interrupted, {left} of {len(tasks)} draws not run (stored: the others)", flush=True)
        certs = _certificates(out.path, points, spec.certificate_strength, progress) \
            if judge and status == "complete" else {}
        rows = point_rows([p for p, _ in points], records, certs)
        paths = {"summary_csv": os.path.join(out.path, "summary.csv"), "summary_md": os.path.join(out.path, "SUMMARY.md"),
                 "draws_csv": os.path.join(out.path, "draws.csv"), "figures": []}
        outputs.write_text(paths["summary_csv"], rows_csv(rows))
        lines = [f"# Sweep `{os.path.basename(path)}`", "",
                 f"- status: {'complete' if status == 'complete' else '**interrupted**: the finished draws only'}",
                 f"- {len(points)} points ({spec.design} design over {', '.join(fields)}) × {spec.draws} draws "
                 f"(true masses drawn within ±arm.mass_uncertainty, random delays; seeds from {spec.base_seed}, the same at "
                 "every point)",
                 f"- base: {spec.scenario}, controller {points[0][1].controller}, "
                 f"{points[0][1].simulation.duration:g} s per run",
                 f"- git commit: `{git['commit']}`" + (" (with uncommitted changes)" if git["dirty"] else ""),
                 f"- draws reused from this directory (stored by an earlier run of the same code and configs): "
                 f"{reused} of {len(tasks)}",
                 "- certificate: " + (f"{spec.certificate_strength} delay-dependent certificate per point "
                                      "(docs/theory.md §5; the mass box and delay bounds of the point's config)"
                                      if certs else "not run (pass --certificate or `certificate: true`)"),
                 "", rows_markdown(rows, fields), ""]
        if status == "complete" and formats:
            for f in fields:
                name = "sweep_" + "".join(c if c.isalnum() else "_" for c in f)
                paths["figures"] += plot_field(rows, f, fields, os.path.join(out.path, "figures", f"{name}.png"),
                                               formats)
            lines += [f"![{f}](figures/{os.path.basename(p)})" for f, p in zip(fields, paths["figures"])]
        outputs.write_text(paths["summary_md"], "\n".join(lines) + "\n")
    return {"rows": rows, "records": records, "reused": reused, "status": status, "paths": paths,
            "wall_time": time.perf_counter() - t0}


def _run(args) -> int:
    from .cli import _check, recycle_of

    _check(args)
    outcome = run_sweep(args.file, args.out, args.scheduler, args.workers, recycle_of(args), args.fresh,
                        True if args.certificate else None, progress=not args.quiet)
    failed = sum(r["failed"] for r in outcome["rows"])
    print(f"wrote {outcome['paths']['summary_md']} ({outcome['wall_time']:.1f} s)")
    for r in outcome["rows"]:
        print(f"  {r['label']}: {r['converged']}/{r['runs']} converged, {r['diverged']} diverged, {r['failed']} failed"
              + (f"; certificate: {r['certificate']}" if r["certificate"] != "not run" else ""))
    if outcome["status"] == "interrupted":
        print("interrupted: the finished draws are stored; rerun the same command to compute only the rest",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    if failed:
        print(f"teleop-drake: error: {failed} sweep draws failed (worker errors, not divergence; see draws.csv "
              "and SUMMARY.md)", file=sys.stderr)
        return EXIT_RUNS_FAILED
    return EXIT_OK


def register(subparsers) -> None:
    """Add the ``sweep`` subcommand to the ``teleop-drake`` parser."""
    from .cli import add_scale_options

    p = subparsers.add_parser("sweep", help="a parameter sweep (grid / random design over config fields), resumable",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("file", help="the sweep YAML (docs/studies.md)")
    p.add_argument("--out", required=True, help="output directory (a rerun into it resumes)")
    p.add_argument("--scheduler", help="Dask scheduler address (tcp://host:8786); default: local process pool")
    p.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    p.add_argument("--certificate", action="store_true",
                   help="judge every IDA-PBC point with the delay-dependent certificate (slow)")
    add_scale_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_run, runs=None)
