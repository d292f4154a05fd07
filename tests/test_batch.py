"""mcl batch: manifest checks, a LocalCluster run (failed rows, the single command bit for bit,
report), resume, and an external ``dask scheduler`` + two ``dask worker`` processes on
127.0.0.1 with one worker killed mid-run.

Cells are the short ``small_bag`` drive (180 scans) with few particles and beams, so a cell
takes about a second."""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from mcl.batch.manifest import ManifestError, parse_manifest

pytest.importorskip("distributed")

FAST = {"particle_filter": {"min_particles": 100, "max_particles": 200},
        "laser": {"max_beams": 30}}
CONTRACT = ["name", "config", "seed", "job", "status", "error", "ate_m", "ate_deg",
            "fail_share", "lost_share", "update_ms_median", "wall_s"]


def _rows(out: Path) -> list[dict]:
    with open(out / "results.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _mcap_counts(path: Path) -> dict[str, int]:
    """Messages per topic of a run.mcap, read back with the mcap package (summary written)."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.statistics is not None, path
    return {ch.topic: summary.statistics.channel_message_counts.get(cid, 0)
            for cid, ch in summary.channels.items()}


def _write(path: Path, doc) -> Path:
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def data(small_bag, tmp_path_factory, helpers):
    """A folder with the small bag, a corrupt bag, a config file and the pose argument."""
    d = tmp_path_factory.mktemp("batch_data")
    (d / "broken.bag").write_bytes(b"#ROSBAG V2.0\n" + os.urandom(300))
    _write(d / "fine.yaml", {**FAST, "motion": {"alpha1": 0.1}})
    _write(d / "fast.yaml", FAST)
    p = small_bag.drive.initial_pose
    return {"dir": d, "bag": small_bag.bag, "truth": small_bag.truth_tum,
            "pose": [p.x, p.y, p.yaw], "pose_arg": small_bag.initial_pose_arg,
            "map": str(helpers.DEMO_MAP)}


def _manifest(data, seeds, jobs=("localize",), broken=True, configs=None) -> dict:
    runs = [{"name": "small", "recording": str(data["bag"]), "map": data["map"],
             "gt": str(data["truth"]), "initial_pose": data["pose"]}]
    if broken:
        runs.append({"recording": "broken.bag", "map": data["map"]})
    return {"runs": runs, "configs": configs or {"fast": FAST, "fine": "fine.yaml"},
            "seeds": list(seeds), "jobs": list(jobs)}


# ------------------------------------------------------------------------------ manifest


@pytest.mark.parametrize("doc, key", [
    ({"runs": []}, "runs"),
    ({"runs": [{"map": "m.yaml"}]}, "runs[0].recording"),
    ({"runs": [{"recording": "a.bag", "map": "m.yaml", "initial_pose": [1, 2]}]},
     "runs[0].initial_pose"),
    ({"runs": [{"recording": "a.bag", "map": "m.yaml", "speed": 1}]}, "runs[0].speed"),
    ({"runs": [{"recording": "a.bag", "map": "m.yaml"}, {"recording": "x/a.bag",
                                                         "map": "m.yaml"}]}, "runs[1].name"),
    ({"runs": [{"recording": "a.bag", "map": "m.yaml", "name": "../up"}]}, "runs[0].name"),
    ({"runs": [{"recording": "a.bag", "map": "m.yaml"}], "seeds": [0, -1]}, "seeds[1]"),
    ({"runs": [{"recording": "a.bag", "map": "m.yaml"}], "seeds": [1, 1]}, "seeds"),
    ({"runs": [{"recording": "a.bag", "map": "m.yaml"}], "jobs": ["localise"]}, "jobs[0]"),
    ({"runs": [{"recording": "a.bag", "map": "m.yaml"}],
      "configs": {"x": {"particle_filter": {"max_particles": "many"}}}}, "configs.x"),
    ({"runs": [{"recording": "a.bag", "map": "m.yaml"}],
      "configs": {"x": {"lazer": {}}}}, "configs.x"),
    ({"runs": [{"recording": "a.bag", "map": "m.yaml"}], "configs": {"x": "nope.yaml"}},
     "configs.x"),
    ({"runs": [{"recording": "a.bag", "map": "m.yaml"}], "configs": {"x": {"mirror":
                                                                           {"tau": 3.0}}}},
     "configs.x"),
    ({"runs": [{"recording": "a.bag", "map": "m.yaml"}], "seed": [1]}, "seed"),
])
def test_manifest_errors_name_the_key(tmp_path, doc, key):
    with pytest.raises(ManifestError) as e:
        parse_manifest(doc, tmp_path / "m.yaml")
    assert str(e.value).startswith(f"{key}:"), str(e.value)


def test_manifest_defaults_paths_and_nav2(tmp_path, helpers):
    m = parse_manifest({"runs": [{"recording": "rec/lab_monday.bag", "map": "m.yaml",
                                  "initial_pose": [1, 2, 0.5]},
                                 {"recording": "/data/fr079.clf.gz", "map": "/m.yaml"}],
                        "configs": {"nav2": str(helpers.NAV2_PARAMS), "inline": None}},
                       tmp_path / "sub" / "m.yaml")
    assert [r.name for r in m.runs] == ["lab_monday", "fr079"]
    assert m.runs[0].recording == tmp_path.resolve() / "sub" / "rec" / "lab_monday.bag"
    assert m.runs[0].initial_pose == (1.0, 2.0, 0.5) and m.runs[1].initial_pose is None
    assert m.seeds == (0,) and m.jobs == ("localize",)
    nav2 = m.configs[0]
    assert nav2.config.laser.combination == "nav2"  # read as a nav2 params file
    assert nav2.with_seed(5).particle_filter.random_seed == 5
    assert m.n_cells == 4


def test_cli_bad_manifest_is_one_line_exit_2(tmp_path, capsys):
    from mcl.cli import main

    man = _write(tmp_path / "m.yaml", {"runs": [{"recording": "a.bag"}]})
    assert main(["batch", str(man), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["mcl batch: error: runs[0].map: missing (required)"]
    assert main(["batch", str(tmp_path / "none.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert main(["batch", str(man), "--out", str(tmp_path / "o"), "--retries", "-1"]) == 2


# ------------------------------------------------------------------------------ LocalCluster


@pytest.fixture(scope="module")
def local_run(data):
    """One batch on a 2-worker LocalCluster: small (ok) and broken (failed) x fast (inline)
    and fine (file) x seeds 0, 1 x localize, plus ab for one config."""
    from mcl.cli import main

    man = _write(data["dir"] / "m.yaml", _manifest(data, [0, 1]))
    out = data["dir"] / "out"
    t0 = time.perf_counter()
    rc = main(["batch", str(man), "--out", str(out), "--workers", "2", "--quiet"])
    return {"rc": rc, "out": out, "manifest": man, "wall": time.perf_counter() - t0}


def test_local_cluster_rows_and_failed_row(local_run, data):
    assert local_run["rc"] == 1  # the broken recording fails, all others are ok
    out = local_run["out"]
    rows = _rows(out)
    with open(out / "results.csv", newline="") as fh:
        header = next(csv.reader(fh))
    assert header[:12] == CONTRACT
    assert len(rows) == 8
    ok = [r for r in rows if r["status"] == "ok"]
    bad = [r for r in rows if r["status"] == "failed"]
    assert {r["name"] for r in ok} == {"small"} and len(ok) == 4
    assert {r["name"] for r in bad} == {"broken"} and len(bad) == 4
    for r in bad:
        assert r["error"] and "\n" not in r["error"] and "broken.bag" in r["error"]
        assert not r["ate_m"]
    for r in ok:
        assert 0.0 <= float(r["ate_m"]) < 0.3 and float(r["update_ms_median"]) > 0
        assert float(r["wall_s"]) > 0 and r["error"] == ""
        cell = out / r["out_dir"]
        assert cell == out / "small" / r["config"] / f"seed{r['seed']}" / "localize"
        assert {"trajectory.tum", "summary.json", "config.yaml", "trajectory.png",
                "health.csv", "run.mcap"} <= {p.name for p in cell.iterdir()}
        s = json.loads((cell / "summary.json").read_text())
        lost = (s.get("health") or {}).get("lost_share")
        assert (r["lost_share"] == "") == (lost is None)
    # the cell's run.mcap (as `mcl localize` writes it) reads back: one pose per trajectory line
    cell = out / "small/fast/seed0/localize"
    assert _mcap_counts(cell / "run.mcap")["/amcl_pose"] == \
        len((cell / "trajectory.tum").read_text().splitlines())
    # the seed reached the filter: two seeds, two trajectories
    a = (out / "small/fast/seed0/localize/trajectory.tum").read_bytes()
    b = (out / "small/fast/seed1/localize/trajectory.tum").read_bytes()
    assert a != b


def test_cell_equals_the_single_command(local_run, data, tmp_path, capsys):
    """The cell small/fine/seed1 is `mcl localize --config fine.yaml --seed 1`, bit for bit
    (the command run here, in this process with its own thread count)."""
    from mcl.cli import main

    single = tmp_path / "single"
    rc = main(["localize", str(data["bag"]), "--map", data["map"], "--out", str(single),
               "--initial-pose", data["pose_arg"], "--gt", str(data["truth"]), "--config",
               str(data["dir"] / "fine.yaml"), "--seed", "1", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    cell = local_run["out"] / "small" / "fine" / "seed1" / "localize"
    assert (single / "trajectory.tum").read_bytes() == (cell / "trajectory.tum").read_bytes()
    assert (single / "config.yaml").read_text() == (cell / "config.yaml").read_text()
    a = json.loads((single / "summary.json").read_text())
    b = json.loads((cell / "summary.json").read_text())
    assert a["ate"] == b["ate"] and a["final"] == b["final"]


def test_report_figures_and_tables(local_run):
    out = local_run["out"]
    text = (out / "report.md").read_text()
    for part in ("## Error distribution per config", "## Configs against `fast`",
                 "## Per recording", "| small | fast | 2/2 |", "| broken | fine | 0/2 |",
                 "## Failed cells", "broken/fast/seed0/localize"):
        assert part in text, part
    for fig in ("error_by_config.png", "config_deltas.png"):
        assert (out / fig).stat().st_size > 5000
        assert f"]({fig})" in text


def test_resume_skips_complete_cells(local_run, data):
    """Rerun with one more seed, the file config edited and one cell's output damaged: only
    what changed, what is damaged and what failed runs again."""
    from mcl.cli import main

    out = local_run["out"]
    keep = out / "small/fast/seed0/localize/trajectory.tum"
    before = keep.stat().st_mtime_ns
    (out / "small/fast/seed1/localize/summary.json").write_text("{trunc")
    _write(data["dir"] / "fine.yaml", {**FAST, "motion": {"alpha1": 0.12}})
    man = _write(data["dir"] / "m2.yaml", _manifest(data, [0, 1, 2], broken=True))
    rc = main(["batch", str(man), "--out", str(out), "--workers", "1", "--quiet"])
    assert rc == 1
    rows = {(r["name"], r["config"], r["seed"]): r for r in _rows(out)}
    assert len(rows) == 12
    cached = {k for k, r in rows.items() if r["cached"] == "true"}
    assert cached == {("small", "fast", "0")}  # the only untouched complete cell
    assert keep.stat().st_mtime_ns == before
    assert rows[("small", "fast", "1")]["status"] == "ok"
    json.loads((out / "small/fast/seed1/localize/summary.json").read_text())
    assert "alpha1: 0.12" in (out / "small/fine/seed0/localize/config.yaml").read_text()
    assert sum(r["status"] == "failed" for r in rows.values()) == 6


# ------------------------------------------------------------------------------ external


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask_cli() -> list[str]:
    return [sys.executable, "-m", "dask"]


class Procs:
    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, args, env=None, log=None) -> subprocess.Popen:
        p = subprocess.Popen(args, env=env, stdout=log or subprocess.DEVNULL,
                             stderr=subprocess.STDOUT, start_new_session=True)
        self.procs.append(p)
        return p

    def kill(self, p: subprocess.Popen) -> None:
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        p.wait(timeout=10)

    def close(self) -> None:
        for p in reversed(self.procs):
            self.kill(p)


@pytest.fixture
def procs():
    ps = Procs()
    yield ps
    ps.close()


def _wait_port(port: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise AssertionError(f"nothing listens on 127.0.0.1:{port} after {timeout} s")


def test_external_scheduler_worker_killed_mid_run(data, procs, tmp_path, helpers):
    env = dict(os.environ, DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES="0",
               PYTHONPATH=os.pathsep.join([str(helpers.REPO), os.environ.get("PYTHONPATH",
                                                                             "")]))
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    log = open(tmp_path / "dask.log", "w")
    procs.start([*_dask_cli(), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                 "--no-dashboard", "--no-show"], env=env, log=log)
    _wait_port(port, 60)
    workers = [procs.start([*_dask_cli(), "worker", address, "--nthreads", "1",
                            "--no-nanny", "--no-dashboard", "--host", "127.0.0.1",
                            "--death-timeout", "60"], env=env, log=log) for _ in range(2)]
    # slower cells (more particles) so that a worker is surely in the middle of one
    slow = {"particle_filter": {"min_particles": 1500, "max_particles": 1500},
            "laser": {"max_beams": 30}}
    man = _write(tmp_path / "m.yaml", _manifest(data, range(4), broken=False,
                                                configs={"slow": slow}))
    out = tmp_path / "out"
    batch = subprocess.Popen([sys.executable, "-m", "mcl.cli", "batch",
                              str(man), "--out", str(out), "--scheduler", address,
                              "--workers", "2", "--quiet"], env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, start_new_session=True)
    procs.procs.append(batch)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and batch.poll() is None:
        started = list(out.glob("small/slow/seed*/localize/config.yaml"))
        if started:
            break
        time.sleep(0.02)
    assert batch.poll() is None, batch.communicate()
    procs.kill(workers[0])  # both workers are busy: this one dies mid-cell
    try:
        stdout, stderr = batch.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        raise AssertionError("mcl batch did not finish within 240 s") from None
    assert batch.returncode == 0, stderr
    rows = _rows(out)
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows), rows
    assert any(int(r["attempts"]) >= 2 for r in rows)  # the killed worker's cell, again
    assert "4 cells: 4 ok, 0 failed" in stdout


# ------------------------------------------------------------------------------ cells


def test_ab_cell_row_and_report(data, tmp_path):
    """An ab cell run in this process (the function a worker runs): its headline figures,
    the single command's files, and the A/B section of the report."""
    from types import SimpleNamespace

    from mcl.batch.cells import expand
    from mcl.batch.report import bootstrap_mean, write_report
    from mcl.jobs.batch import run_cell

    m = parse_manifest(_manifest(data, [3], jobs=["ab"], broken=False,
                                 configs={"fast": FAST}), data["dir"] / "m_ab.yaml")
    (cell,) = expand(m)
    row = run_cell(cell.payload(tmp_path))
    assert row["status"] == "ok", row
    folder = tmp_path / "small" / "fast" / "seed3" / "ab"
    ab = json.loads((folder / "ab.json").read_text())
    assert row["ab_ate_m_with"] == ab["with_mirror"]["ate_m"] == row["ate_m"]
    assert row["ab_ate_m_without"] == ab["without_mirror"]["ate_m"]
    assert row["ab_ate_delta_m"] == pytest.approx(row["ab_ate_m_with"] - row["ab_ate_m_without"])
    for arm in ("with_mirror", "without_mirror"):  # both arms' run.mcap, as `mcl ab` writes
        n = len((folder / arm / "trajectory.tum").read_text().splitlines())
        counts = _mcap_counts(folder / arm / "run.mcap")
        assert counts["/amcl_pose"] == counts["/scan"] == n > 0, (arm, counts)
    rows = [{**row, "name": "small", "config": "fast", "seed": 3, "job": "ab"},
            {**row, "name": "small", "config": "fast", "seed": 4, "job": "ab",
             "ab_ate_delta_m": row["ab_ate_delta_m"] + 0.01}]
    res = SimpleNamespace(n_skipped=0, workers=0, notes=[])
    files = write_report(tmp_path, rows, m, res)
    text = (tmp_path / "report.md").read_text()
    assert "## A/B: the mirror stage" in text and "ab_deltas" in files
    mean, lo, hi = bootstrap_mean([r["ab_ate_delta_m"] for r in rows])
    assert lo <= mean <= hi and f"{mean:+.4f} m [{lo:+.4f}, {hi:+.4f}], n = 2" in text


def test_bootstrap_interval():
    from mcl.batch.report import bootstrap_mean

    rng = __import__("numpy").random.default_rng(1)
    x = rng.normal(0.2, 0.1, 200)
    m, lo, hi = bootstrap_mean(x)
    assert lo < 0.2 < hi and hi - lo == pytest.approx(2 * 1.96 * 0.1 / 200 ** 0.5, rel=0.25)
    assert bootstrap_mean(x) == (m, lo, hi)  # seeded
    assert bootstrap_mean([0.5])[1:] == (None, None)
