"""The batch's table and report: ``DIR/results.csv`` and ``DIR/report.md`` with its figures.

``results.csv``: one row per cell, columns :data:`COLUMNS` (the contract's first twelve, then
the A/B and diagnosis headline figures, then bookkeeping). Empty fields are values a cell does
not have (no ground truth: no ATE; ``lost_share`` where the summary has no health section).
For an ``ab`` cell the common columns are those of its run with the mirror stage.

``report.md`` (and the same as one page, ``report.html``: mcl.reports.batch):

* ``error_by_config.png``: the distribution of the translation ATE per config (every
  localize cell with ground truth, else every ab cell's run with the mirror stage; one dot
  per recording x seed, box = quartiles);
* ``config_deltas.png``: each config against the first, paired by recording and seed
  (localize ATE), mean difference with a 95 % bootstrap confidence interval;
* ``ab_deltas.png``: the mirror stage's A/B difference (ATE with - without) per config, mean
  with a 95 % bootstrap confidence interval;
* a per-recording table (recording x config: cells ok, median ATE, failure and lost shares,
  median update time, mean A/B difference) and the failed cells with their errors.

Bootstrap: 4000 resamples of the paired differences (seeded: the report is reproducible),
percentile interval; with fewer than 2 pairs there is no interval.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

COLUMNS = ("name", "config", "seed", "job", "status", "error", "ate_m", "ate_deg",
           "fail_share", "lost_share", "update_ms_median", "wall_s",
           "ab_ate_m_with", "ab_ate_m_without", "ab_ate_delta_m", "ab_ate_ratio",
           "ab_fail_share_with", "ab_fail_share_without", "ab_trajectory_distance_mean_m",
           "ab_mirror_beam_share", "diag_findings", "diag_n_findings", "diag_scans",
           "cpu_s", "attempts", "worker", "cached", "out_dir")
N_BOOT = 4000


def _num(v) -> float | None:
    if v is None or isinstance(v, bool):
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return str(v)


def write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in COLUMNS])


def bootstrap_mean(values, n: int = N_BOOT, seed: int = 0) -> tuple[float, float | None,
                                                                      float | None]:
    """(mean, low, high): the mean and its 95 % percentile bootstrap interval."""
    a = np.asarray([v for v in values if v is not None], dtype=np.float64)
    if a.size == 0:
        return float("nan"), None, None
    m = float(a.mean())
    if a.size < 2:
        return m, None, None
    rng = np.random.default_rng(seed)
    means = a[rng.integers(0, a.size, size=(n, a.size))].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return m, float(lo), float(hi)


def _ok(rows, job=None):
    return [r for r in rows if r.get("status") == "ok" and (job is None or r["job"] == job)]


def _fmt(v, spec: str) -> str:
    v = _num(v)
    return "-" if v is None else format(v, spec)


def _figure(w: float, h: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def _ate_job(rows) -> str:
    """The job whose ATE the distribution shows: localize, else ab (its with-mirror run)."""
    if any(_num(r.get("ate_m")) is not None for r in _ok(rows, "localize")):
        return "localize"
    return "ab"


def _error_figure(out: Path, rows, configs) -> str | None:
    job = _ate_job(rows)
    data = {c: [_num(r.get("ate_m")) for r in _ok(rows, job) if r["config"] == c]
            for c in configs}
    data = {c: [v for v in vs if v is not None] for c, vs in data.items()}
    data = {c: vs for c, vs in data.items() if vs}
    if not data:
        return None
    fig = _figure(max(4.0, 1.2 * len(data) + 2), 3.6)
    ax = fig.subplots()
    names = list(data)
    ax.boxplot([data[c] for c in names], showfliers=False, widths=0.5)
    rng = np.random.default_rng(0)
    for k, c in enumerate(names, start=1):
        x = k + rng.uniform(-0.12, 0.12, len(data[c]))
        ax.plot(x, data[c], "o", ms=3.5, alpha=0.7, color="tab:blue")
    ax.set_xticks(range(1, len(names) + 1), names)
    ax.set_ylabel("translation ATE [m]")
    ax.set_title(f"{job}: ATE per config (one dot per recording x seed)", fontsize=9)
    ax.grid(True, axis="y", lw=0.4, alpha=0.5)
    fig.savefig(out / "error_by_config.png", dpi=130)
    return "error_by_config.png"


def _config_deltas(rows, configs) -> dict:
    """config -> paired ATE differences against the first config (localize cells)."""
    if len(configs) < 2:
        return {}
    by = {(r["name"], r["seed"], r["config"]): _num(r.get("ate_m")) for r in
          _ok(rows, "localize")}
    ref = configs[0]
    out = {}
    for c in configs[1:]:
        d = [by[(n, s, c)] - by[(n, s, ref)] for (n, s, cc) in by
             if cc == c and by.get((n, s, c)) is not None and by.get((n, s, ref)) is not None]
        if d:
            out[c] = d
    return out


def _ab_deltas(rows, configs) -> dict:
    out = {}
    for c in configs:
        d = [_num(r.get("ab_ate_delta_m")) for r in _ok(rows, "ab") if r["config"] == c]
        d = [v for v in d if v is not None]
        if d:
            out[c] = d
    return out


def _delta_figure(out: Path, deltas: dict, name: str, title: str, ylabel: str) -> str | None:
    if not deltas:
        return None
    fig = _figure(max(4.0, 1.2 * len(deltas) + 2), 3.4)
    ax = fig.subplots()
    for k, d in enumerate(deltas.values()):
        m, lo, hi = bootstrap_mean(d)
        if lo is not None:
            ax.errorbar([k], [m], yerr=[[m - lo], [hi - m]], fmt="o", capsize=5,
                        color="tab:red")
        else:
            ax.plot([k], [m], "o", color="tab:red")
        ax.plot(k + np.linspace(-0.15, 0.15, len(d)), d, ".", color="0.5", ms=3)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xticks(range(len(deltas)), list(deltas))
    ax.set_xlim(-0.6, len(deltas) - 0.4)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(True, axis="y", lw=0.4, alpha=0.5)
    fig.savefig(out / name, dpi=130)
    return name


def _ci_text(d: list[float]) -> str:
    m, lo, hi = bootstrap_mean(d)
    ci = f"[{lo:+.4f}, {hi:+.4f}]" if lo is not None else "(one pair: no interval)"
    return f"{m:+.4f} m {ci}, n = {len(d)}"


def _median(vals):
    v = [x for x in (_num(a) for a in vals) if x is not None]
    return float(np.median(v)) if v else None


def _mean(vals):
    v = [x for x in (_num(a) for a in vals) if x is not None]
    return float(np.mean(v)) if v else None


def markdown(rows, manifest, res, figs: dict) -> str:
    configs = [c.name for c in manifest.configs]
    n_ok = sum(r.get("status") == "ok" for r in rows)
    lines = ["# Batch report", "",
             f"Manifest `{manifest.path}`: {len(manifest.runs)} recording(s) x "
             f"{len(configs)} config(s) x {len(manifest.seeds)} seed(s) x "
             f"{len(manifest.jobs)} job(s) = {len(rows)} cells; **{n_ok} ok, "
             f"{len(rows) - n_ok} failed**"
             + (f", {res.n_skipped} complete from an earlier run" if res.n_skipped else "")
             + ".", ""]
    if res.workers:
        lines.append(f"Cluster: {res.workers} worker(s) on {res.hosts} host(s), scheduler "
                     f"`{res.scheduler}`; {res.startup_s:.1f} s to start, {res.run_s:.1f} s "
                     f"running" + (f", {res.resubmitted} cell(s) resubmitted after a worker "
                                   f"or scheduler loss" if res.resubmitted else "") + ".")
    walls = [_num(r.get("wall_s")) for r in rows if not r.get("cached")]
    walls = [w for w in walls if w is not None]
    if walls:
        lines.append(f"Cell wall time (this run): median {np.median(walls):.2f} s, max "
                     f"{max(walls):.2f} s, total {sum(walls):.1f} s.")
    if res.notes:
        lines += [""] + [f"Note: {n}" for n in res.notes]
    lines += ["", "Table: `results.csv` (one row per cell).", ""]
    lines += ["## Error distribution per config", ""]
    if figs.get("error_by_config"):
        lines += [f"![ATE per config]({figs['error_by_config']})", ""]
        job = _ate_job(rows)
        if job == "ab":
            lines += ["(No localize cell: the ab cells' runs with the mirror stage.)", ""]
        for c in configs:
            v = [_num(r.get("ate_m")) for r in _ok(rows, job) if r["config"] == c]
            v = [x for x in v if x is not None]
            if v:
                q = np.percentile(v, [25, 50, 75])
                lines.append(f"- `{c}`: median {q[1]:.4f} m (quartiles {q[0]:.4f} .. "
                             f"{q[2]:.4f}), n = {len(v)}")
        lines.append("")
    else:
        lines += ["No localize cell with ground truth: no ATE to show.", ""]
    cd = _config_deltas(rows, configs)
    if cd:
        lines += [f"## Configs against `{configs[0]}` (paired by recording and seed)", "",
                  f"![config deltas]({figs['config_deltas']})", ""]
        lines += [f"- `{c}` - `{configs[0]}`: ATE {_ci_text(d)}" for c, d in cd.items()]
        lines.append("")
    ab = _ab_deltas(rows, configs)
    if "ab" in manifest.jobs:
        lines += ["## A/B: the mirror stage (ATE with - without)", ""]
        if ab:
            lines += [f"![A/B deltas]({figs['ab_deltas']})", ""]
            lines += [f"- `{c}`: {_ci_text(d)} (95 % bootstrap interval)" for c, d in
                      ab.items()]
        else:
            lines.append("No A/B cell with ground truth: no ATE difference to show.")
        lines.append("")
    lines += ["## Per recording", "",
              "| recording | config | cells ok | ATE median [m] | ATE median [deg] | "
              "fail share | lost share | update median [ms] | A/B ATE delta [m] |",
              "|---|---|---|---|---|---|---|---|---|"]
    for run in manifest.runs:
        for c in configs:
            rs = [r for r in rows if r["name"] == run.name and r["config"] == c]
            if not rs:
                continue
            ok = [r for r in rs if r.get("status") == "ok"]
            loc = [r for r in ok if r["job"] in ("localize", "ab")]
            lines.append(
                f"| {run.name} | {c} | {len(ok)}/{len(rs)} | "
                f"{_fmt(_median(r.get('ate_m') for r in loc), '.4f')} | "
                f"{_fmt(_median(r.get('ate_deg') for r in loc), '.3f')} | "
                f"{_fmt(_mean(r.get('fail_share') for r in loc), '.1%')} | "
                f"{_fmt(_mean(r.get('lost_share') for r in loc), '.1%')} | "
                f"{_fmt(_median(r.get('update_ms_median') for r in loc), '.2f')} | "
                f"{_fmt(_mean(r.get('ab_ate_delta_m') for r in ok), '+.4f')} |")
    lines.append("")
    diag = _ok(rows, "diagnose")
    if diag:
        lines += ["## Diagnosis findings", "", "| recording | config | seed | findings |",
                  "|---|---|---|---|"]
        lines += [f"| {r['name']} | {r['config']} | {r['seed']} | "
                  f"{(r.get('diag_findings') or '').replace(';', ', ') or 'none'} |"
                  for r in diag]
        lines.append("")
    failed = [r for r in rows if r.get("status") != "ok"]
    if failed:
        lines += ["## Failed cells", "", "| cell | error |", "|---|---|"]
        lines += [f"| {r['name']}/{r['config']}/seed{r['seed']}/{r['job']} | "
                  f"{str(r.get('error') or '').replace('|', '/')} |" for r in failed]
        lines.append("")
    lines += ["Lost share: null where the localizer's summary has no health section. For an "
              "`ab` cell, ATE / failure / lost share / update time are its run with the "
              "mirror stage.", ""]
    return "\n".join(lines)


def write_report(out: Path, rows: list[dict], manifest, res) -> dict:
    """Write results.csv, the figures and report.md into ``out``; the files written."""
    out = Path(out)
    configs = [c.name for c in manifest.configs]
    write_csv(out / "results.csv", rows)
    figs = {"error_by_config": _error_figure(out, rows, configs),
            "config_deltas": _delta_figure(
                out, _config_deltas(rows, configs), "config_deltas.png",
                f"localize ATE: config - {configs[0]} (mean, 95 % bootstrap CI)",
                "ATE difference [m]"),
            "ab_deltas": _delta_figure(
                out, _ab_deltas(rows, configs), "ab_deltas.png",
                "A/B: ATE with - without the mirror stage (mean, 95 % bootstrap CI)",
                "ATE difference [m]")}
    (out / "report.md").write_text(markdown(rows, manifest, res, figs))
    from ..reports import write_batch_html

    write_batch_html(out, rows, manifest, res, figs)
    files = {"results": str(out / "results.csv"), "report": str(out / "report.md"),
             "report_html": str(out / "report.html")}
    files.update({k: str(out / v) for k, v in figs.items() if v})
    return files
