"""``report.html`` of ``mcl ab``: the mirror stage on and off, on one page.

    write_ab_html(out_dir, ab, figures, scrub)

* headline figures and the metrics of both runs (the table of report.md);
* the error over time of both runs (``errors.png``, with ground truth);
* the map with both paths and the mirror estimates with their 2-sigma ellipses
  (``mirrors_map.png``) and the tracked mirrors as a table;
* a scan scrubber: a slider over the replayed scans (every third scan of the run with the
  mirror stage, at most :data:`MAX_SCANS`) that draws on a canvas, over the map, the chosen
  scan's raw end points, the beams the stage folded (raw end point red, where the stage put
  it a black cross), the tracked mirrors with their 2-sigma band, the robot and the path.

``scrub`` is what :func:`mcl.jobs.ab._scan_figure` collected: ``{"bearings": (n,) base-frame
bearings, "laser_xy": (2,), "scans": [(stamp, pose (3,), ranges (n,), ranges_out (n,)), ...]}``
(ranges_out: the stage's output; a beam is folded where it differs from the input). The scans
travel as JSON: ranges in centimetres as integers (-1: no return), the folded beams as
``[index, cm]`` pairs, the map as a PNG crop of the region the scans cover.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np

from ..errors import MclError
from .page import Page, esc, figure, fmt, kpis, note, png_data_uri, table

MAX_SCANS = 300  # scans in the scrubber (evenly chosen; the one with most folded beams kept)
MAX_BEAMS = 720  # beams per scan in the scrubber (every k-th unfolded beam; folded ones all)
MAX_MAP_PX = 1600  # the map crop's longer side

METRIC_ROWS = [("ATE [m]", "ate_m", ".4f"), ("ATE [deg]", "ate_deg", ".3f"),
               ("ATE max [m]", "ate_max_m", ".3f"),
               ("failure share", "fail_share", ".1%"), ("lost share", "lost_share", ".1%"),
               ("time to converge [s]", "time_to_converge_s", ".2f"),
               ("update median [ms]", "update_ms_median", ".2f"),
               ("preprocess median [ms]", "preprocess_ms_median", ".3f"),
               ("weigh median [ms]", "weigh_ms_median", ".3f"),
               ("mirror-beam share", "mirror_beam_share", ".2%"),
               ("mirrors tracked", "mirrors_tracked", "d"),
               ("mirrors confirmed", "mirrors_confirmed", "d"),
               ("updates", "updates", "d"), ("frames", "frames", "d")]

SCRUB_JS = r"""
(function(){
  var box = document.getElementById('scrubber'); if (!box) return;
  var D = JSON.parse(document.getElementById('scan-data').textContent);
  var cv = document.getElementById('scan-canvas'), ctx = cv.getContext('2d');
  var sl = document.getElementById('scan-slider'), out = document.getElementById('scan-info');
  var showRaw = document.getElementById('show-raw');
  var showFold = document.getElementById('show-folded');
  var follow = document.getElementById('follow');
  var F = D.view, v = F, img = new Image(), ready = false, W = 0, H = 0, timer = null;
  follow.checked = (window.innerWidth || 1000) < 600 && (F[1] - F[0]) > 2 * D.zoom;
  function pickView(){
    if (!follow.checked) { v = F; return; }
    var p = D.scans[Number(sl.value)].p, z = D.zoom;
    v = [p[0] - z, p[0] + z, p[1] - z, p[1] + z];
  }
  sl.max = String(D.scans.length - 1); sl.value = String(D.best);
  function X(x){ return (x - v[0]) / (v[1] - v[0]) * W; }
  function Y(y){ return (v[3] - y) / (v[3] - v[2]) * H; }
  function size(){
    pickView();
    var aspect = (v[3] - v[2]) / (v[1] - v[0]);
    var w = box.clientWidth || 600, maxH = Math.max(240, (window.innerHeight || 800) * 0.75);
    if (w * aspect > maxH) w = maxH / aspect;
    var dpr = window.devicePixelRatio || 1;
    cv.style.width = Math.round(w) + 'px'; cv.style.height = Math.round(w * aspect) + 'px';
    cv.width = Math.max(1, Math.round(w * dpr));
    cv.height = Math.max(1, Math.round(w * aspect * dpr));
    W = cv.width; H = cv.height; draw();
  }
  function line(pts, colour, width, dash){
    if (pts.length < 2) return;
    ctx.beginPath(); ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.setLineDash(dash || []);
    ctx.moveTo(X(pts[0][0]), Y(pts[0][1]));
    for (var i = 1; i < pts.length; i++) ctx.lineTo(X(pts[i][0]), Y(pts[i][1]));
    ctx.stroke(); ctx.setLineDash([]);
  }
  function draw(){
    if (!W) return;
    pickView();
    var k = Number(sl.value), s = D.scans[k], px = Math.max(2, W / 380);
    ctx.fillStyle = '#ddd'; ctx.fillRect(0, 0, W, H);
    if (ready) {
      var iw = img.width / (F[1] - F[0]), ih = img.height / (F[3] - F[2]);
      ctx.globalAlpha = 0.7;
      ctx.drawImage(img, (v[0] - F[0]) * iw, (F[3] - v[3]) * ih, (v[1] - v[0]) * iw,
                    (v[3] - v[2]) * ih, 0, 0, W, H);
      ctx.globalAlpha = 1;
    }
    if (D.truth) line(D.truth, '#777', px * 0.8, [4 * px, 3 * px]);
    line(D.path, '#1f77b4', px * 0.8);
    D.mirrors.forEach(function(m){
      var nx = m[6], ny = m[7];
      ctx.beginPath(); ctx.fillStyle = 'rgba(214,39,40,0.18)';
      ctx.moveTo(X(m[0] + nx * m[4]), Y(m[1] + ny * m[4]));
      ctx.lineTo(X(m[2] + nx * m[5]), Y(m[3] + ny * m[5]));
      ctx.lineTo(X(m[2] - nx * m[5]), Y(m[3] - ny * m[5]));
      ctx.lineTo(X(m[0] - nx * m[4]), Y(m[1] - ny * m[4]));
      ctx.closePath(); ctx.fill();
      ctx.setLineDash(m[8] ? [] : [3 * px, 3 * px]);
      line([[m[0], m[1]], [m[2], m[3]]], '#d62728', px * 1.6);
    });
    var c = Math.cos(s.p[2]), sn = Math.sin(s.p[2]);
    var lx = s.p[0] + c * D.laser[0] - sn * D.laser[1];
    var ly = s.p[1] + sn * D.laser[0] + c * D.laser[1];
    var folded = {}, nf = 0, nr = 0;
    s.f.forEach(function(f){ folded[f[0]] = f[1]; nf++; });
    if (showRaw.checked) {
      ctx.fillStyle = '#1f77b4';
      for (var i = 0; i < s.r.length; i++) {
        var r = s.r[i]; if (r < 0 || (i in folded)) continue;
        var a = s.p[2] + D.bearings[i];
        ctx.fillRect(X(lx + r / 100 * Math.cos(a)) - px / 2, Y(ly + r / 100 * Math.sin(a)) - px / 2,
                     px, px);
        nr++;
      }
    }
    if (showFold.checked) {
      s.f.forEach(function(f){
        var i = f[0], r = s.r[i], a = s.p[2] + D.bearings[i], ca = Math.cos(a), sa = Math.sin(a);
        if (r < 0) return;
        var rx = X(lx + r / 100 * ca), ry = Y(ly + r / 100 * sa);
        ctx.fillStyle = '#d62728'; ctx.fillRect(rx - px, ry - px, 2 * px, 2 * px);
        if (f[1] >= 0) {
          var fx = X(lx + f[1] / 100 * ca), fy = Y(ly + f[1] / 100 * sa);
          ctx.beginPath(); ctx.strokeStyle = 'rgba(214,39,40,0.35)'; ctx.lineWidth = px * 0.5;
          ctx.moveTo(rx, ry); ctx.lineTo(fx, fy); ctx.stroke();
          ctx.beginPath(); ctx.strokeStyle = '#000'; ctx.lineWidth = px * 0.7;
          ctx.moveTo(fx - 2 * px, fy - 2 * px); ctx.lineTo(fx + 2 * px, fy + 2 * px);
          ctx.moveTo(fx - 2 * px, fy + 2 * px); ctx.lineTo(fx + 2 * px, fy - 2 * px); ctx.stroke();
        }
      });
    }
    var R = 6 * px, hx = X(s.p[0]), hy = Y(s.p[1]);
    ctx.beginPath(); ctx.fillStyle = '#ff7f0e'; ctx.strokeStyle = '#000'; ctx.lineWidth = px * 0.5;
    ctx.moveTo(hx + R * c, hy - R * sn);
    ctx.lineTo(hx + R * 0.6 * Math.cos(s.p[2] + 2.4), hy - R * 0.6 * Math.sin(s.p[2] + 2.4));
    ctx.lineTo(hx + R * 0.6 * Math.cos(s.p[2] - 2.4), hy - R * 0.6 * Math.sin(s.p[2] - 2.4));
    ctx.closePath(); ctx.fill(); ctx.stroke();
    out.textContent = 'scan ' + (k + 1) + ' / ' + D.scans.length + ' \u00b7 t = +' +
      (s.t - D.t0).toFixed(2) + ' s (stamp ' + s.t.toFixed(2) + ') \u00b7 ' + nf + ' of ' +
      s.n + ' beams folded \u00b7 pose (' +
      s.p[0].toFixed(2) + ', ' + s.p[1].toFixed(2) + ', ' +
      (s.p[2] * 180 / Math.PI).toFixed(1) + '\u00b0)';
    cv.setAttribute('data-scan', String(k)); cv.setAttribute('data-folded', String(nf));
    cv.setAttribute('data-raw-drawn', String(nr));
  }
  function step(d){
    sl.value = String(Math.min(D.scans.length - 1, Math.max(0, Number(sl.value) + d)));
    draw();
  }
  sl.addEventListener('input', draw);
  showRaw.addEventListener('change', draw); showFold.addEventListener('change', draw);
  follow.addEventListener('change', size);
  document.getElementById('scan-prev').addEventListener('click', function(){ step(-1); });
  document.getElementById('scan-next').addEventListener('click', function(){ step(1); });
  document.getElementById('scan-best').addEventListener('click', function(){
    sl.value = String(D.best); draw();
  });
  var play = document.getElementById('scan-play');
  play.addEventListener('click', function(){
    if (timer) { clearInterval(timer); timer = null; play.textContent = 'play'; return; }
    play.textContent = 'pause';
    timer = setInterval(function(){
      if (Number(sl.value) >= D.scans.length - 1) sl.value = '-1';
      step(1);
    }, 150);
  });
  img.onload = function(){ ready = true; draw(); };
  img.src = D.map;
  window.addEventListener('resize', size);
  size();
})();
"""


def _path_xy(traj, max_points: int = 1500) -> list:
    if traj is None or not len(traj):
        return []
    p = np.asarray(traj.poses if hasattr(traj, "poses") else traj, dtype=np.float64)[:, :2]
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) > max_points:
        p = p[np.linspace(0, len(p) - 1, max_points).astype(int)]
    return np.round(p, 3).tolist()


def _map_crop(omap, lo, hi) -> tuple[str, list]:
    """A PNG data URI of the map region [lo, hi] (cell-aligned, top row first) and its view
    [xmin, xmax, ymin, ymax]."""
    from PIL import Image

    from ..plotting import map_rgb

    x0, x1, y0, y1 = omap.extent()
    res = (x1 - x0) / omap.width
    # cells of the view, which may reach past the map (unknown there: the mirror images of
    # a scan lie behind the mirror, often off the map)
    i0, i1 = math.floor((lo[0] - x0) / res), math.ceil((hi[0] - x0) / res)
    j0, j1 = math.floor((lo[1] - y0) / res), math.ceil((hi[1] - y0) / res)
    i1, j1 = max(i1, i0 + 1), max(j1, j0 + 1)
    full = map_rgb(omap.data)
    rgb = np.empty((j1 - j0, i1 - i0, 3), np.uint8)
    rgb[...] = map_rgb(np.full((1, 1), -1, np.int8))[0, 0]
    a0, a1 = max(i0, 0), min(i1, omap.width)
    b0, b1 = max(j0, 0), min(j1, omap.height)
    if a1 > a0 and b1 > b0:
        rgb[b0 - j0:b1 - j0, a0 - i0:a1 - i0] = full[b0:b1, a0:a1]
    im = Image.fromarray(np.ascontiguousarray(rgb[::-1]))
    side = max(im.size)
    if side > MAX_MAP_PX:
        f = MAX_MAP_PX / side
        im = im.resize((max(1, round(im.size[0] * f)), max(1, round(im.size[1] * f))),
                       Image.Resampling.NEAREST)
    buf = io.BytesIO()
    im.save(buf, format="PNG", optimize=True)
    view = [x0 + i0 * res, x0 + i1 * res, y0 + j0 * res, y0 + j1 * res]
    return png_data_uri(buf.getvalue()), [round(v, 4) for v in view]


def _mirror_bands(mirrors: list) -> list:
    """[x1, y1, x2, y2, band1, band2, nx, ny, confirmed]: each mirror with its 2-sigma
    across-segment band at either end (mirror_pre.plotting.end_ellipse) along the normal."""
    from mirror_pre.plotting import end_ellipse

    out = []
    for m in mirrors:
        p1, p2 = np.asarray(m["p1"], float), np.asarray(m["p2"], float)
        if not (np.all(np.isfinite(p1)) and np.all(np.isfinite(p2))):
            continue
        d = p2 - p1
        n = np.array([-d[1], d[0]]) / max(float(np.hypot(*d)), 1e-9)
        bands = []
        for end in ("p1", "p2"):
            try:
                _, _, h, _ = end_ellipse(m, end)
                bands.append(h / 2 if math.isfinite(h) else 0.0)
            except (KeyError, ValueError, TypeError):
                bands.append(0.0)
        out.append([*np.round(p1, 3).tolist(), *np.round(p2, 3).tolist(),
                    round(bands[0], 4), round(bands[1], 4), round(float(n[0]), 5),
                    round(float(n[1]), 5), bool(m.get("confirmed", True))])
    return out


def scrub_data(scrub: dict, omap, mirrors: list, path=None, truth=None) -> dict | None:
    """The scrubber's JSON (see the module docstring); None without scans."""
    scans = scrub.get("scans") or [] if scrub else []
    if not scans:
        return None
    b = np.asarray(scrub["bearings"], dtype=np.float64)
    n = b.size
    scans = [s for s in scans if np.asarray(s[2]).size == n
             and np.all(np.isfinite(np.asarray(s[1], dtype=np.float64)))]
    if not scans:
        return None
    nf = [int(np.sum(_changed(s[2], s[3]))) for s in scans]
    best = int(np.argmax(nf))
    keep = np.unique(np.r_[np.linspace(0, len(scans) - 1, min(len(scans), MAX_SCANS))
                           .astype(int), best])
    stride = max(1, math.ceil(n / MAX_BEAMS))
    lxy = np.asarray(scrub["laser_xy"], dtype=np.float64)
    out, pts = [], []
    for k in keep:
        t, pose, r, ro = scans[k]
        r, ro = np.asarray(r, np.float64), np.asarray(ro, np.float64)
        pose = np.asarray(pose, np.float64)
        ch = _changed(r, ro)
        ok = np.isfinite(r) & (r > 0)
        sel = np.zeros(n, bool)
        sel[::stride] = True
        sel |= ch
        cm = np.where(ok & sel, np.round(np.where(ok, r, 0) * 100), -1).astype(np.int64)
        fi = np.flatnonzero(ch)
        fo = np.where(np.isfinite(ro[fi]) & (ro[fi] > 0), np.round(np.nan_to_num(ro[fi]) * 100),
                      -1).astype(np.int64)
        out.append({"t": round(float(t), 3), "p": np.round(pose, 4).tolist(), "n": int(n),
                    "r": cm.tolist(), "f": np.column_stack([fi, fo]).tolist()})
        c, s_ = math.cos(pose[2]), math.sin(pose[2])
        lx, ly = pose[0] + c * lxy[0] - s_ * lxy[1], pose[1] + s_ * lxy[0] + c * lxy[1]
        rr = r[ok]
        a = pose[2] + b[ok]
        pts.append(np.column_stack([lx + rr * np.cos(a), ly + rr * np.sin(a)]))
        pts.append(pose[None, :2])
    a = np.concatenate(pts)
    a = a[np.all(np.isfinite(a), axis=1)]
    lo, hi = a.min(axis=0) - 0.5, a.max(axis=0) + 0.5
    # a few far returns (long corridors, glass) must not shrink the rest to a speck: at most
    # 2 m past the 1st / 99th percentile of the end points
    lo = np.maximum(lo, np.percentile(a, 1, axis=0) - 2.0)
    hi = np.minimum(hi, np.percentile(a, 99, axis=0) + 2.0)
    src, view = _map_crop(omap, lo, hi)
    return {"map": src, "view": view, "bearings": np.round(b, 5).tolist(),
            "laser": np.round(lxy, 4).tolist(), "mirrors": _mirror_bands(mirrors),
            "path": _path_xy(path), "truth": _path_xy(truth) or None,
            "best": int(np.searchsorted(keep, best)), "t0": out[0]["t"],
            "zoom": 5.0, "scans": out}


def _changed(r, ro) -> np.ndarray:
    r, ro = np.asarray(r, np.float64), np.asarray(ro, np.float64)
    return ~((ro == r) | (np.isnan(ro) & np.isnan(r)))


def _scrubber(data: dict | None, any_confirmed: bool) -> str:
    if data is None:
        return note("No scans were replayed (no trajectory of the run with the mirror stage): "
                    "nothing to scrub.")
    total = sum(len(s["f"]) for s in data["scans"])
    msg = "" if total else note(
        "The mirror stage folded no beam in the replayed scans"
        + ("" if any_confirmed else " (it confirmed no mirror)") + ": the scrubber shows the "
        "raw scans.")
    return (msg + '<div class="scrubber" id="scrubber">'
            '<canvas id="scan-canvas" width="600" height="400" role="img" '
            'aria-label="the chosen scan over the map"></canvas>'
            '<div class="controls"><button type="button" id="scan-prev" aria-label="previous '
            'scan">&#9664;</button><input type="range" id="scan-slider" min="0" max="0" '
            'value="0" step="1" aria-label="scan"><button type="button" id="scan-next" '
            'aria-label="next scan">&#9654;</button><button type="button" id="scan-play">'
            'play</button><button type="button" id="scan-best">most folded</button>'
            '<label><input type="checkbox" id="show-raw" checked> raw beams</label>'
            '<label><input type="checkbox" id="show-folded" checked> folded beams</label>'
            '<label><input type="checkbox" id="follow"> follow the robot</label></div>'
            '<div id="scan-info" class="muted" aria-live="polite"></div>'
            '<div class="legend"><span><i style="background:#1f77b4"></i>raw end points'
            '</span><span><i style="background:#d62728"></i>mirror-image end points (folded)'
            '</span><span>&#10005; where the stage put them</span><span><i style="background:'
            'rgba(214,39,40,.35)"></i>tracked mirror, 2-sigma band</span><span><i style='
            '"background:#ff7f0e"></i>robot (estimate)</span></div></div>')


def _mirror_table(mirrors: list) -> str:
    if not mirrors:
        return note("The run with the mirror stage tracked no mirror.")
    bands = {k: b for k, b in enumerate(_mirror_bands(mirrors))}
    rows = []
    for k, m in enumerate(mirrors):
        p1, p2 = m.get("p1", [math.nan] * 2), m.get("p2", [math.nan] * 2)
        length = float(np.hypot(p2[0] - p1[0], p2[1] - p1[1]))
        b1, b2 = (1000 * bands[k][4], 1000 * bands[k][5]) if k in bands else (None, None)
        rows.append([k, "yes" if m.get("confirmed") else "no",
                     f"({p1[0]:.3f}, {p1[1]:.3f})", f"({p2[0]:.3f}, {p2[1]:.3f})",
                     (fmt(length, ".3f"), length), (fmt(b1, ".1f"), b1), (fmt(b2, ".1f"), b2),
                     m.get("n_scans")])
    return table(["#", "confirmed", "p1 [m]", "p2 [m]", "length [m]",
                  "2-sigma across at p1 [mm]", "at p2 [mm]", "scans"], rows, sortable=True,
                 table_id="mirror-table", numeric={0, 4, 5, 6, 7})


def ab_html(out_dir, ab: dict, figures: dict, scrub: dict | None = None) -> str:
    """The page (HTML text); see the module docstring."""
    from ..io.tum import read_tum
    from ..maps import load_map

    out = Path(out_dir)
    w, wo, d = ab["with_mirror"], ab["without_mirror"], ab.get("difference", {})
    gt = ab.get("gt")
    page = Page("A/B: the mirror stage on and off",
                f"Recording <code>{esc(ab.get('recording'))}</code>, map "
                f"<code>{esc(ab.get('map'))}</code>"
                + (f", ground truth <code>{esc(gt)}</code>" if gt else ", no ground truth")
                + ". Same config and seed; only the preprocessing stage differs.", kind="ab")
    heads = []
    if d.get("ate_ratio") is not None:
        heads.append(("ATE with / without", f"{d['ate_ratio']:.2f}"))
    for key, label, spec in (("ate_m", "ATE with [m]", ".4f"),):
        if w.get(key) is not None:
            heads.append((label, fmt(w[key], spec)))
            heads.append(("ATE without [m]", fmt(wo.get(key), spec)))
    if d.get("trajectory_distance_mean_m") is not None:
        heads.append(("paths apart, mean [m]", fmt(d["trajectory_distance_mean_m"], ".3f")))
    heads.append(("mirror-beam share", fmt(w.get("mirror_beam_share"), ".2%")))
    heads.append(("mirrors confirmed", fmt(w.get("mirrors_confirmed"), "d")))
    rows = [[label, (fmt(w.get(k), s), w.get(k)), (fmt(wo.get(k), s), wo.get(k))]
            for label, k, s in METRIC_ROWS if w.get(k) is not None or wo.get(k) is not None]
    extra = [note(f"{name.replace('_', ' ')} run: {ab[name]['error']}")
             for name in ("with_mirror", "without_mirror") if ab[name].get("error")]
    page.section("Summary", kpis(heads), *extra,
                 table(["", "with mirror stage", "without"], rows, table_id="metrics",
                       numeric={1, 2}), id="summary")
    if "errors" in figures:
        page.section("Error over time", figure(out / figures["errors"],
                                               "translation and heading error of both runs "
                                               "against the ground truth"), id="errors")
    else:
        page.section("Error over time", note(
            "No ground truth (--gt): no error over time. The two paths are compared with "
            "each other instead (summary)."), id="errors")
    mirrors = []
    mfile = out / "with_mirror" / "mirrors.json"
    if mfile.is_file():
        try:
            mirrors = json.loads(mfile.read_text())
        except ValueError:
            mirrors = []
    page.section("Map, paths and mirrors",
                 figure(out / figures["mirrors_map"], "the map with the estimated path of "
                        "each run (left: with the mirror stage, with its mirror estimates and "
                        "2-sigma ellipses)") if "mirrors_map" in figures else "",
                 "<h3>Tracked mirrors</h3>", _mirror_table(mirrors), id="map")
    path = truth = None
    try:
        path = read_tum(out / "with_mirror" / "trajectory.tum")
    except MclError:  # a missing path only leaves the line out
        path = None
    if gt:
        try:
            truth = read_tum(gt)
        except MclError:
            truth = None
    data = scrub_data(scrub or {}, load_map(ab["map"]), mirrors, path, truth) \
        if scrub else None
    parts = [_scrubber(data, any(m.get("confirmed") for m in mirrors))]
    if "mirror_scan" in figures:
        parts.append("<details><summary>The scan with the most mirror-image beams, as a "
                     "static figure</summary>" + figure(out / figures["mirror_scan"], "the "
                     "scan with the most mirror-image beams (mirror_scan.png)") + "</details>")
    page.section("Scan scrubber: raw and folded beams", *parts, id="scans")
    if data is not None:
        page.embed(data, "scan-data")
        page.script(SCRUB_JS)
    mcap = all((Path(out_dir) / n / "run.mcap").is_file()
               for n in ("with_mirror", "without_mirror"))
    page.section("Files", "<p>Per run: <code>with_mirror/</code> and <code>without_mirror/"
                 "</code> (what <code>mcl localize</code> writes); the comparison in "
                 "<code>ab.json</code>; the same in Markdown in <code>report.md</code>."
                 + (" Open <code>with_mirror/run.mcap</code> and <code>without_mirror/"
                    "run.mcap</code> side by side in Foxglove to watch both runs scan by "
                    "scan." if mcap else "") + "</p>", id="files")
    return page.html()


def write_ab_html(out_dir, ab: dict, figures: dict, scrub: dict | None = None) -> Path:
    """Write ``out_dir/report.html``; its path."""
    p = Path(out_dir) / "report.html"
    p.write_text(ab_html(out_dir, ab, figures, scrub), encoding="utf-8")
    return p
