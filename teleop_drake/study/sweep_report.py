"""A sweep's results: one summary row per point (convergence fraction, MSE quantiles, the certificate's
verdict beside the simulated one), as CSV and Markdown, and a figure per swept field."""

import csv
import io
import math

import numpy as np

from .montecarlo import summarize

#: Quantiles of MSE(e_k) reported per point.
QUANTILES = (0.5, 0.95)


def point_rows(points: list, records: list, certificates: dict | None = None) -> list:
    """One dict per design point: its field values, counts (runs, failed, converged, bounded,
    diverged, interrupted), fraction converged / not diverged over the runs that finished, the
    median and 95th percentile of MSE(e_k) per joint over the runs that ran (diverged ones included:
    their MSE is up to the divergence), and the certificate's verdict (``certificates`` by label)."""
    from .sweep import point_label

    by_label: dict = {}
    for r in records:
        by_label.setdefault(r["label"], []).append(r)
    summary = summarize([r for r in records if not r.get("interrupted")])
    rows = []
    for point in points:
        label = point_label(point)
        rs = by_label.get(label, [])
        s = summary.get(label, {})
        finished = s.get("runs", 0)
        row = {**{f"field:{k}": v for k, v in point.items()}, "label": label, "runs": finished,
               "interrupted": sum(bool(r.get("interrupted")) for r in rs), "failed": s.get("failed", 0),
               "converged": s.get("converged", 0), "bounded": s.get("bounded", 0), "diverged": s.get("diverged", 0),
               "fraction_converged": s.get("fraction_converged", float("nan")),
               "fraction_not_diverged": s.get("fraction_not_diverged", float("nan"))}
        ok = [r for r in rs if r.get("ok") and r["metrics"].get("mse")]
        for k in range(max((len(r["metrics"]["mse"]) for r in ok), default=2)):
            vals = np.asarray([r["metrics"]["mse"][k] for r in ok if math.isfinite(r["metrics"]["mse"][k])])
            for q in QUANTILES:
                row[f"mse_e{k + 1}_q{int(q * 100)}"] = float(np.quantile(vals, q)) if vals.size else float("nan")
        cert = (certificates or {}).get(label)
        row["certificate"] = cert["verdict"] if cert else "not run"
        row["certified"] = cert.get("certified") if cert else None
        rows.append(row)
    return rows


def rows_csv(rows: list) -> str:
    """The summary rows as CSV text (a header of every key, in first-seen order)."""
    columns = list(dict.fromkeys(k for r in rows for k in r))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def rows_markdown(rows: list, fields: list) -> str:
    """The summary rows as a Markdown table: the fields, counts, fractions, MSE quantiles, certificate."""
    def g(x):
        return f"{x:.3g}" if isinstance(x, float) and math.isfinite(x) else ("n/a" if isinstance(x, float) else str(x))

    mse_cols = [k for k in rows[0] if k.startswith("mse_")] if rows else []
    head = [*fields, "runs", "failed", "converged", "bounded", "diverged", "frac. converged", "frac. not diverged",
            *[c.replace("_q", " q") for c in mse_cols], "certificate"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [g(r[f"field:{f}"]) for f in fields] + [str(r[k]) for k in ("runs", "failed", "converged", "bounded",
                                                                              "diverged")]
        cells += [g(r["fraction_converged"]), g(r["fraction_not_diverged"])] + [g(r[c]) for c in mse_cols]
        cells.append(r["certificate"])
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_field(rows: list, field: str, fields: list, path: str, formats=("png",)) -> list:
    """Figure for one swept field: the fraction converged (top; filled markers where the certificate
    holds, hollow where it does not, crosses where it was not run) and the median and 95th
    percentile of MSE(e_k) (bottom, log scale) against the field's value.  Points that share the
    other fields' values are joined by a line (one per combination, in the legend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plots import ONE_COLUMN, STYLE, save_figure

    others = [f for f in fields if f != field]
    groups: dict = {}
    for r in rows:
        key = tuple(r[f"field:{f}"] for f in others)
        groups.setdefault(key, []).append(r)
    mse_cols = [k for k in (rows[0] if rows else {}) if k.startswith("mse_")]
    with plt.rc_context(STYLE):
        fig, (top, bottom) = plt.subplots(2, 1, figsize=(ONE_COLUMN, 4.2), sharex=True, layout="constrained")
        for n, (key, rs) in enumerate(groups.items()):
            rs = sorted(rs, key=lambda r: r[f"field:{field}"])
            x = [r[f"field:{field}"] for r in rs]
            colour = f"C{n % 10}"
            name = ", ".join(f"{f}={v:.3g}" for f, v in zip(others, key)) if others else None
            top.plot(x, [r["fraction_converged"] for r in rs], "-", color=colour, lw=0.8, label=name)
            for xi, r in zip(x, rs):
                marker, face = ("x", colour) if r["certified"] is None else ("o", colour if r["certified"] else "none")
                top.plot([xi], [r["fraction_converged"]], marker, color=colour, mfc=face, ms=4)
            for c, style in zip(mse_cols, ("-", "--", "-.", ":")):
                bottom.plot(x, [max(r[c], 1e-12) if math.isfinite(r[c]) else np.nan for r in rs], style,
                            color=colour, lw=0.8, marker=".", ms=3)
        top.set_ylabel("fraction converged"), top.set_ylim(-0.05, 1.05), top.grid(alpha=0.3)
        bottom.set_yscale("log"), bottom.set_ylabel("MSE [rad²]"), bottom.set_xlabel(field), bottom.grid(alpha=0.3)
        from matplotlib.lines import Line2D

        handles = [Line2D([], [], color="k", ls=s, label=c.replace("mse_e", "MSE e").replace("_q", " q"))
                   for c, s in zip(mse_cols, ("-", "--", "-.", ":"))]
        bottom.legend(handles=handles, fontsize=6, ncol=2)
        cert_handles = [Line2D([], [], marker="o", ls="", color="k", label="certified"),
                        Line2D([], [], marker="o", ls="", color="k", mfc="none", label="not certified"),
                        Line2D([], [], marker="x", ls="", color="k", label="not judged")]
        if others and len(groups) <= 8:
            top.legend(fontsize=6)
        else:
            top.legend(handles=cert_handles, fontsize=6)
        top.set_title(f"sweep over {field}: {sum(r['runs'] for r in rows)} runs", fontsize=8)
    return save_figure(fig, path, formats)
