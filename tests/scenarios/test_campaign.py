"""Campaigns: the same figures on the local pool and on Dask, resumption after a kill -9."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from oins.cli import main
from oins.scenarios.campaign import run_campaign, run_dir

TINY = Path(__file__).resolve().parents[1] / "data" / "tiny-20s.toml"


def _without_timing(d):
    return {k: v for k, v in d.items() if k != "timing"}


def _metrics(path):
    return _without_timing(json.loads((path / "metrics.json").read_text()))


@pytest.fixture(scope="module")
def local_campaign(tmp_path_factory, tiny_scenario):
    """Seeds 0, 1, 2 of tiny-20s on the local process pool: (folder, campaign.json contents)."""
    out = tmp_path_factory.mktemp("campaign") / "local"
    return out, run_campaign(tiny_scenario, out, range(3), executor="local", workers=2)


def test_local_and_dask_give_the_same_figures(tmp_path, tiny_scenario, local_campaign):
    distributed = pytest.importorskip("dask.distributed")
    local, a = local_campaign
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        b = run_campaign(tiny_scenario, tmp_path / "dask", range(3), executor="dask", scheduler=cluster.scheduler_address)
    assert b["timing"]["runs_flown"] == 3 and b["timing"]["executor"] == "dask"
    assert _without_timing(a) == _without_timing(b)
    assert json.loads((local / "campaign.json").read_text())["figures"] == b["figures"]
    for s in range(3):
        assert _metrics(run_dir(local, s)) == _metrics(run_dir(tmp_path / "dask", s))


def test_local_workers_fly_one_run_each(local_campaign):
    """3 runs on 2 local workers: each in a process of its own (its peak memory is its own)."""
    local, _ = local_campaign
    runs = [json.loads((run_dir(local, s) / "metrics.json").read_text()) for s in range(3)]
    assert [m["timing"]["process_runs"] for m in runs] == [1, 1, 1]


def test_aggregates_are_the_runs_figures(local_campaign):
    local, a = local_campaign
    runs = [_metrics(run_dir(local, s)) for s in range(3)]
    h = [m["filter"]["horizontal_error_m"]["rmse"] for m in runs]
    f = a["figures"]["filter_horizontal_rms_m"]
    assert f["mean"] == pytest.approx(np.mean(h), rel=1e-12) and f["max"] == max(h) and f["runs"] == 3
    assert f["p50"] == pytest.approx(np.median(h), rel=1e-12)
    assert len(set(h)) == 3  # three seeds, three different flights
    # NEES: the mean over runs and epochs against chi2(dof R K) / (R K)
    e = a["nees"]["nees_all"]
    k = e["epochs"]
    assert e["dof"] == 9 and k == runs[0]["filter"]["epochs"] > 10
    assert e["chi2_95_interval"] == pytest.approx(list(chi2.ppf([0.025, 0.975], 9 * 3 * k) / (3 * k)))
    assert e["chi2_95_interval"][0] < 9 < e["chi2_95_interval"][1]
    assert e["nees_mean"] == pytest.approx(np.mean([m["filter"]["nees"]["all"]["mean"] for m in runs]))
    assert e["inside"] == (e["chi2_95_interval"][0] <= e["nees_mean"] <= e["chi2_95_interval"][1])
    assert e["anees"]["epochs"] == k and e["anees"]["bounds_95"] == pytest.approx(
        list(chi2.ppf([0.025, 0.975], 9 * 3) / 3))
    # the 3-dof blocks too
    assert a["nees"]["nees_position"]["dof"] == 3 and "chi2_95_interval" in a["nees"]["nees_position"]
    # and their average over the runs per epoch (ANEES), from nav.csv's nees_* columns
    navs = [np.genfromtxt(run_dir(local, s) / "nav.csv", delimiter=",", names=True) for s in range(3)]
    for block in ("position", "velocity", "attitude"):
        an = a["nees"][f"nees_{block}"]["anees"]
        assert an["bounds_95"] == pytest.approx(list(chi2.ppf([0.025, 0.975], 3 * 3) / 3))
        per_epoch = np.mean([nv[f"nees_{block}"][:an["epochs"]] for nv in navs], axis=0)
        assert an["mean"] == pytest.approx(float(np.mean(per_epoch)), rel=1e-9)
    assert "epochs inside" in (local / "campaign.html").read_text()
    html = (local / "campaign.html").read_text()
    assert "data:image/png;base64" in html and "<h2>NEES</h2>" in html and "average NEES per epoch" in html


def test_resume_flies_only_the_missing_runs(tmp_path, tiny_scenario, local_campaign):
    local, a = local_campaign
    out = tmp_path / "c"
    shutil.copytree(local, out)
    stamp = (run_dir(out, 0) / "metrics.json").stat().st_mtime_ns
    (run_dir(out, 1) / "metrics.json").unlink()  # as if killed while flying seed 1
    s2 = run_campaign(tiny_scenario, out, range(3), workers=1)
    assert s2["timing"]["runs_flown"] == 1
    assert (run_dir(out, 0) / "metrics.json").stat().st_mtime_ns == stamp
    assert _without_timing(s2) == _without_timing(a)
    s3 = run_campaign(tiny_scenario, out, range(3))
    assert s3["timing"]["runs_flown"] == 0 and _without_timing(s3) == _without_timing(a)


def test_other_settings_are_refused(tmp_path, local_campaign, capsys):
    local, _ = local_campaign
    shutil.copytree(local, tmp_path / "c")
    before = sorted(p.name for p in (tmp_path / "c" / "runs").iterdir())
    assert main(["campaign", str(TINY), "--runs", "3", "--duration", "6", "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "other settings" in err and "duration_s" in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in (tmp_path / "c" / "runs").iterdir()) == before
    assert main(["campaign", str(TINY), "--out", str(tmp_path / "x")]) == 2
    assert "--runs" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_kill_9_half_way_then_resume(tmp_path, local_campaign):
    """`oins campaign` killed with SIGKILL (its process group) after its first finished run; the
    rerun flies only the runs without metrics.json and gives the figures of an unbroken campaign."""
    _, whole = local_campaign
    out = tmp_path / "mc"
    cmd = [sys.executable, "-m", "oins.cli", "campaign", str(TINY), "--runs", "3", "--workers", "1",
           "--out", str(out)]
    env = dict(os.environ, PYOPENGL_PLATFORM="osmesa")
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True, env=env)
    try:
        deadline = time.time() + 300
        while not (run_dir(out, 0) / "metrics.json").exists():
            assert p.poll() is None and time.time() < deadline, "the campaign ended before its first run"
            time.sleep(0.1)
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
    done = [s for s in range(3) if (run_dir(out, s) / "metrics.json").exists()]
    assert 1 <= len(done) < 3 and not (out / "campaign.json").exists()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads((out / "campaign.json").read_text())
    assert summary["timing"]["runs_flown"] == 3 - len(done)
    assert f"({3 - len(done)} flown now)" in r.stdout and "filter horizontal error, RMS" in r.stdout
    assert _without_timing(summary) == json.loads(json.dumps(_without_timing(whole)))


_ORPHAN = '''
import multiprocessing as mp, os, sys, time
from concurrent.futures import ProcessPoolExecutor
from oins.scenarios.campaign import die_with_parent

def task(path):
    with open(path + ".tmp", "w") as fh:
        fh.write(str(os.getpid()))
    os.replace(path + ".tmp", path)
    time.sleep(120)

if __name__ == "__main__":
    with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"), initializer=die_with_parent,
                             initargs=(os.getpid(),)) as pool:
        pool.submit(task, sys.argv[1])
        time.sleep(120)
'''


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as fh:
            return not any(line.startswith("State:") and "Z" in line.split()[1] for line in fh)
    except FileNotFoundError:
        return False


def test_workers_end_when_the_campaign_is_killed(tmp_path):
    """A campaign killed with SIGKILL cannot stop its pool: each worker watches its parent and
    ends itself (a killed seed-male-wave campaign's worker went on flying for 17 minutes)."""
    import signal
    import subprocess
    import sys

    script = tmp_path / "orphan.py"
    script.write_text(_ORPHAN)
    pid_file = tmp_path / "worker.pid"
    parent = subprocess.Popen([sys.executable, str(script), str(pid_file)])
    try:
        t0 = time.monotonic()
        while not pid_file.exists() and time.monotonic() - t0 < 120:
            time.sleep(0.2)
        worker = int(pid_file.read_text())
        assert _alive(worker)
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        t0 = time.monotonic()
        while _alive(worker) and time.monotonic() - t0 < 30:
            time.sleep(0.2)
        assert not _alive(worker)
    finally:
        if parent.poll() is None:
            parent.kill()
