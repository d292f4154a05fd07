"""``report.html`` of ``mcl diagnose``: the sim-vs-real diagnosis on one page.

    write_diagnose_html(out_dir, doc, figures)

``doc`` is diagnosis.json's content, ``figures`` the file names the diagnosis wrote. The page:

* the fit before / after (residual RMSE, log-likelihood per beam) and the headline figures;
* the mismatch map (real end points that disagree, worst cells, fitted mirror / glass
  segments and unmapped-object regions);
* each finding as a card (``article.finding``): what it means, its parameters with their
  uncertainty, where to look, and its evidence: the held-out gain per beam with the gain of
  every cross-validation fold (an inline SVG bar chart, nats summed over the fold's held-out
  beams; a bar below zero is a fold the effect did not help), the residual RMSE before ->
  after and the share it explains;
* the residuals before / after (histogram, scan x beam image) and the specular / clutter
  figures where the diagnosis drew them;
* the rejected candidates (sortable: by gain) with the reason, the notes, the rounds of
  self-localization, and the replay command.
"""

from __future__ import annotations

import math
from pathlib import Path

from .page import Page, esc, figure, fmt, kpis, note, svg_figure, table

CAPTIONS = {
    "mismatch_map.png": "real end points that disagree with the map (red), the worst cells "
                        "(magenta), fitted mirror (cyan) / glass (green) segments and "
                        "unmapped-object regions",
    "residual_hist.png": "residual z_real - z_sim before and after the fitted effects "
                         "(density)",
    "residual_image.png": "residual per scan (rows) and beam (columns), before",
    "specular.png": "end points without (left) and with (right) the fitted specular surfaces",
    "clutter.png": "mixed pixels and unmapped objects",
}


def _num(v) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _short(v: float) -> str:
    a = abs(v)
    if a >= 1e6:
        return f"{v / 1e6:.3g}M"
    if a >= 1e3:
        return f"{v / 1e3:.3g}k"
    return f"{v:.3g}"


def gain_svg(gains: list, width: int = 320, height: int = 90) -> str:
    """Bars of the held-out log-likelihood gain of each cross-validation fold (nats, summed
    over the fold's held-out beams), zero as the axis; a fold below zero in red."""
    vals = [g for g in (_num(x) for x in gains)]
    fin = [g for g in vals if g is not None]
    if not fin:
        return ""
    lo, hi = min(0.0, *fin), max(0.0, *fin)
    span = (hi - lo) or 1.0
    pad_l, pad_r, pad_t, pad_b = 44, 6, 6, 16
    iw, ih = width - pad_l - pad_r, height - pad_t - pad_b

    def y(v):
        return pad_t + (hi - v) / span * ih

    n = max(1, len(vals))
    bw = iw / n
    parts = [f'<svg viewBox="0 0 {width} {height}" '
             f'role="img" class="gain-chart" aria-label="held-out gain per fold">',
             f'<line x1="{pad_l}" x2="{width - pad_r}" y1="{y(0):.1f}" y2="{y(0):.1f}" '
             f'stroke="#555" stroke-width="1"/>',
             f'<text x="{pad_l - 4}" y="{y(hi) + 8:.1f}" font-size="9" text-anchor="end">'
             f'{_short(hi)}</text>',
             f'<text x="{pad_l - 4}" y="{y(lo):.1f}" font-size="9" text-anchor="end">'
             f'{_short(lo)}</text>']
    for k, g in enumerate(vals):
        if g is None:
            continue
        top, bot = y(max(g, 0.0)), y(min(g, 0.0))
        colour = "#1e8449" if g >= 0 else "#c0392b"
        parts.append(f'<rect class="fold" x="{pad_l + k * bw + bw * 0.15:.1f}" y="{top:.1f}" '
                     f'width="{bw * 0.7:.1f}" height="{max(bot - top, 0.5):.1f}" '
                     f'fill="{colour}"><title>fold {k + 1}: {g:.4g} nats/beam</title></rect>')
        parts.append(f'<text x="{pad_l + (k + 0.5) * bw:.1f}" y="{height - 4}" font-size="9" '
                     f'text-anchor="middle">{k + 1}</text>')
    parts.append("</svg>")
    return "".join(parts)


def rmse_svg(before: float | None, after: float | None, width: int = 320) -> str:
    """Two bars: the residual RMSE before and after the effect."""
    b, a = _num(before), _num(after)
    if b is None or a is None:
        return ""
    top = max(b, a) or 1.0
    out = [f'<svg viewBox="0 0 {width} 44" role="img" '
           f'class="rmse-chart" aria-label="residual RMSE before and after">']
    for k, (lab, v, c) in enumerate((("before", b, "#999"), ("after", a, "#1f6fb2"))):
        w = (width - 120) * v / top
        out.append(f'<text x="0" y="{14 + 20 * k}" font-size="10">{lab}</text>'
                   f'<rect x="44" y="{5 + 20 * k}" width="{max(w, 0.5):.1f}" height="13" '
                   f'fill="{c}"/><text x="{48 + w:.1f}" y="{15 + 20 * k}" font-size="10">'
                   f'{1000 * v:.1f} mm</text>')
    out.append("</svg>")
    return "".join(out)


def _params(f: dict) -> str:
    unc = f.get("uncertainty") or {}
    rows = []
    for k, v in (f.get("parameters") or {}).items():
        if k == "where" or isinstance(v, (dict, list)):
            continue
        u = unc.get(k)
        rows.append(f"<dt>{esc(k)}</dt><dd>{esc(fmt(v, '.5g'))}"
                    + (f" &plusmn; {esc(fmt(u, '.2g'))}" if _num(u) is not None else "")
                    + "</dd>")
    return "".join(rows)


def finding_card(f: dict, k: int) -> str:
    gain = _num(f.get("heldout_gain_per_beam"))
    folds = f.get("heldout_gain_per_fold") or []
    where = f.get("where") or {}
    look = where.get("look_at", "") if isinstance(where, dict) else str(where)
    neg = sum(1 for g in folds if (_num(g) or 0.0) < 0)
    ev = (f"held-out gain {fmt(gain, '.4f')} nats/beam over {len(folds)} fold(s)"
          + (f", {neg} below zero" if neg else ", every fold positive" if folds else ""))
    return (f'<article class="card finding" id="finding-{k}" data-effect="{esc(f["effect"])}">'
            f'<h3>{esc(f["effect"])}</h3><p>{esc(f.get("explanation", ""))}</p>'
            f"<dl>{_params(f)}"
            f"<dt>held-out gain</dt><dd>{esc(fmt(gain, '.4f'))} nats/beam</dd>"
            f"<dt>residual RMSE</dt><dd>{esc(fmt(_num(f.get('residual_rmse_before_m')), '.4f'))}"
            f" &rarr; {esc(fmt(_num(f.get('residual_rmse_after_m')), '.4f'))} m</dd>"
            f"<dt>explained</dt><dd>{esc(fmt(_num(f.get('explained_share')), '.0%'))}</dd>"
            + (f"<dt>where</dt><dd>{esc(look)}</dd>" if look else "")
            + "</dl>"
            + svg_figure(gain_svg(folds), "evidence: the held-out log-likelihood gain of "
                         "each fold (nats over its held-out beams); " + ev)
            + svg_figure(rmse_svg(f.get("residual_rmse_before_m"),
                                  f.get("residual_rmse_after_m")),
                         "residual RMSE before / after this effect")
            + "</article>")


def diagnose_html(out_dir, doc: dict, figures: list) -> str:
    """The page (HTML text); see the module docstring."""
    out = Path(out_dir)
    figs = [f for f in figures if (out / f).is_file()]
    fb = (doc.get("fit") or {}).get("before") or {}
    fa = (doc.get("fit") or {}).get("after") or {}
    findings = doc.get("findings") or []
    page = Page("Sim-vs-real diagnosis",
                f"Recording <code>{esc(doc.get('recording'))}</code>, map "
                f"<code>{esc(doc.get('map'))}</code>; poses: {esc(doc.get('poses_source'))}; "
                f"{esc(doc.get('scans'))} scans of {esc(doc.get('beams_per_scan'))} beams.",
                kind="diagnose")
    page.section("Summary", kpis([
        ("findings", str(len(findings))),
        ("residual RMSE before [m]", fmt(_num(fb.get("residual_rmse_m")), ".4f")),
        ("after [m]", fmt(_num(fa.get("residual_rmse_m")), ".4f")),
        ("log-lik/beam before", fmt(_num(fb.get("loglik_per_beam")), ".4f")),
        ("after", fmt(_num(fa.get("loglik_per_beam")), ".4f"))]),
        table(["", "before", "after"],
              [["residual RMSE [m]", fmt(_num(fb.get("residual_rmse_m")), ".4f"),
                fmt(_num(fa.get("residual_rmse_m")), ".4f")],
               ["log-likelihood per beam", fmt(_num(fb.get("loglik_per_beam")), ".4f"),
                fmt(_num(fa.get("loglik_per_beam")), ".4f")]], table_id="fit",
              numeric={1, 2}), id="summary")
    if "mismatch_map.png" in figs:
        page.section("Mismatch map", figure(out / "mismatch_map.png",
                                            CAPTIONS["mismatch_map.png"]), id="mismatch")
    cards = "".join(finding_card(f, k) for k, f in enumerate(findings))
    page.section("Findings", f'<div class="cards">{cards}</div>' if cards else note(
        "Nothing significant is missing from the simulation: no candidate effect improved "
        "the held-out likelihood."), id="findings")
    res = [figure(out / n, CAPTIONS[n]) for n in ("residual_hist.png", "residual_image.png")
           if n in figs]
    page.section("Residuals before / after", f'<div class="grid">{"".join(res)}</div>'
                 if res else note("No residual figure was written."), id="residuals")
    other = [figure(out / n, CAPTIONS.get(n, n)) for n in figs
             if n not in ("mismatch_map.png", "residual_hist.png", "residual_image.png")]
    if other:
        page.section("Specular surfaces and clutter", f'<div class="grid">{"".join(other)}'
                     "</div>", id="specular")
    rej = doc.get("rejected") or []
    if rej:
        rows = [[r.get("effect"), (fmt(_num(r.get("heldout_gain_per_beam")), ".4f"),
                                   _num(r.get("heldout_gain_per_beam"))), r.get("reason", "")]
                for r in rej]
        page.section("Rejected candidates", table(["effect", "held-out gain [nats/beam]",
                                                   "reason"], rows, sortable=True,
                                                  table_id="rejected", numeric={1}),
                     id="rejected")
    rounds = doc.get("rounds") or []
    if rounds:
        rows = [[r.get("round"), fmt(1000 * (_num(r.get("localization_lag_s")) or math.nan),
                                     ".1f"),
                 fmt(1000 * (_num(r.get("delay_s")) or 0.0), ".1f"),
                 ", ".join(fmt(_num(v), ".4f") for v in (r.get("mount_offset") or []))]
                for r in rounds]
        page.section("Self-localization rounds", table(
            ["round", "localization lag [ms]", "latency fitted [ms]", "mount offset"], rows,
            table_id="rounds", numeric={0, 1, 2}), id="rounds")
    notes = doc.get("notes") or []
    page.section("Notes", "<ul>" + "".join(f"<li>{esc(n)}</li>" for n in notes) + "</ul>"
                 if notes else "<p class=muted>none</p>",
                 f"<p>Replay: <code>mcl simulate SCENE --effects {esc(doc.get('profile'))}"
                 "</code></p>", id="notes")
    return page.html()


def write_diagnose_html(out_dir, doc: dict, figures: list) -> Path:
    """Write ``out_dir/report.html``; its path."""
    p = Path(out_dir) / "report.html"
    p.write_text(diagnose_html(out_dir, doc, figures), encoding="utf-8")
    return p
