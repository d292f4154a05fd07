"""``report.html`` of ``mcl batch``: the results table and the distributions on one page.

    write_batch_html(out_dir, rows, manifest, res, figures)

``rows``: the cells (results.csv's rows as dicts), ``figures``: report.md's figures
(``error_by_config``, ``config_deltas``, ``ab_deltas``: file names or None). The page:

* the batch at a glance (cells ok / failed, cluster, wall time);
* the distributions: the ATE per config (box plot with one dot per recording x seed), each
  config against the first, the A/B difference per config (figures of report.md), and the
  quartiles per config as a table;
* the results table, one row per cell, sortable by any column (click a header; numbers
  numerically, empty cells last), failed cells in red with their error.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .page import Page, esc, figure, fmt, kpis, note, table

#: results.csv's columns shown in the table (label, key, format)
TABLE_COLUMNS = (("recording", "name", None), ("config", "config", None),
                 ("seed", "seed", "d"), ("job", "job", None), ("status", "status", None),
                 ("ATE [m]", "ate_m", ".4f"), ("ATE [deg]", "ate_deg", ".3f"),
                 ("fail share", "fail_share", ".1%"), ("lost share", "lost_share", ".1%"),
                 ("update median [ms]", "update_ms_median", ".2f"),
                 ("A/B ATE with [m]", "ab_ate_m_with", ".4f"),
                 ("A/B ATE without [m]", "ab_ate_m_without", ".4f"),
                 ("A/B delta [m]", "ab_ate_delta_m", "+.4f"),
                 ("mirror-beam share", "ab_mirror_beam_share", ".2%"),
                 ("findings", "diag_findings", None), ("wall [s]", "wall_s", ".2f"),
                 ("attempts", "attempts", "d"), ("cached", "cached", None),
                 ("error", "error", None))

CAPTIONS = {"error_by_config": "translation ATE per config: box = quartiles, one dot per "
                               "recording x seed",
            "config_deltas": "each config against the first, paired by recording and seed: "
                             "mean ATE difference with its 95 % bootstrap interval",
            "ab_deltas": "the mirror stage's A/B difference (ATE with - without) per config, "
                         "mean with its 95 % bootstrap interval"}


def _num(v) -> float | None:
    if v is None or isinstance(v, bool) or v == "":
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _cell(row: dict, key: str, spec: str | None):
    v = row.get(key)
    if spec is None:
        if isinstance(v, bool):
            return "yes" if v else "no"
        if key == "diag_findings" and v:
            return str(v).replace(";", ", ")
        return "" if v is None else str(v)
    f = _num(v)
    if f is None:
        return ("-", "")
    if spec == "d":
        return (str(int(f)), repr(f))
    return (format(f, spec), repr(f))


def _config_table(rows: list[dict], configs: list[str]) -> str:
    out = []
    for c in configs:
        rs = [r for r in rows if r.get("config") == c]
        ok = [r for r in rs if r.get("status") == "ok"]
        ate = [v for v in (_num(r.get("ate_m")) for r in ok if r.get("job") in
                           ("localize", "ab")) if v is not None]
        q = np.percentile(ate, [25, 50, 75]).tolist() if ate else [None] * 3
        ab = [v for v in (_num(r.get("ab_ate_delta_m")) for r in ok) if v is not None]
        out.append([c, f"{len(ok)}/{len(rs)}", len(ate),
                    (fmt(q[1], ".4f"), q[1] if q[1] is not None else ""),
                    (fmt(q[0], ".4f"), q[0] if q[0] is not None else ""),
                    (fmt(q[2], ".4f"), q[2] if q[2] is not None else ""),
                    (fmt(float(np.mean(ab)), "+.4f"), float(np.mean(ab))) if ab else ("-", "")])
    return table(["config", "cells ok", "ATE n", "ATE median [m]", "ATE q25 [m]",
                  "ATE q75 [m]", "A/B delta mean [m]"], out, sortable=True,
                 table_id="config-table", numeric={2, 3, 4, 5, 6})


def batch_html(out_dir, rows: list[dict], manifest, res, figures: dict) -> str:
    """The page (HTML text); see the module docstring."""
    out = Path(out_dir)
    configs = [c.name for c in manifest.configs]
    n_ok = sum(r.get("status") == "ok" for r in rows)
    page = Page("Batch report",
                f"Manifest <code>{esc(manifest.path)}</code>: {len(manifest.runs)} "
                f"recording(s) x {len(configs)} config(s) x {len(manifest.seeds)} seed(s) x "
                f"{len(manifest.jobs)} job(s) = {len(rows)} cells.", kind="batch")
    walls = [w for w in (_num(r.get("wall_s")) for r in rows if not r.get("cached"))
             if w is not None]
    heads = [("cells ok", f"{n_ok}/{len(rows)}"), ("failed", str(len(rows) - n_ok))]
    if getattr(res, "n_skipped", 0):
        heads.append(("from an earlier run", str(res.n_skipped)))
    if walls:
        heads += [("cell wall median [s]", f"{np.median(walls):.2f}"),
                  ("total [s]", f"{sum(walls):.1f}")]
    info = []
    if getattr(res, "workers", 0):
        info.append(note(f"Cluster: {res.workers} worker(s) on {res.hosts} host(s), scheduler "
                         f"{res.scheduler}; {res.startup_s:.1f} s to start, {res.run_s:.1f} s "
                         f"running" + (f", {res.resubmitted} cell(s) resubmitted"
                                       if getattr(res, "resubmitted", 0) else "") + "."))
    info += [note(str(n)) for n in (getattr(res, "notes", None) or [])]
    page.section("Summary", kpis(heads), *info, id="summary")
    figs = [figure(out / figures[k], CAPTIONS[k], fig_id=f"fig-{k}")
            for k in ("error_by_config", "config_deltas", "ab_deltas") if figures.get(k)]
    page.section("Distributions", f'<div class="grid">{"".join(figs)}</div>' if figs else
                 note("No cell with ground truth: no ATE to show."),
                 "<h3>Per config</h3>", _config_table(rows, configs), id="distributions")
    cols = [c for c in TABLE_COLUMNS
            if c[1] in ("name", "config", "seed", "job", "status", "error")
            or any(r.get(c[1]) not in (None, "") for r in rows)]
    body = [[_cell(r, key, spec) for _, key, spec in cols] for r in rows]
    numeric = {k for k, c in enumerate(cols) if c[2] is not None}
    page.section("Results (click a header to sort)",
                 table([c[0] for c in cols], body, sortable=True, table_id="results",
                       numeric=numeric,
                       row_classes=["" if r.get("status") == "ok" else "failed" for r in rows]),
                 "<p class=muted>The same in <code>results.csv</code>; for an <code>ab</code> "
                 "cell ATE / failure / lost share / update time are its run with the mirror "
                 "stage.</p>", id="results")
    return page.html()


def write_batch_html(out_dir, rows: list[dict], manifest, res, figures: dict) -> Path:
    """Write ``out_dir/report.html``; its path."""
    p = Path(out_dir) / "report.html"
    p.write_text(batch_html(out_dir, rows, manifest, res, figures), encoding="utf-8")
    return p
