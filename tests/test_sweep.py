"""`icarus sweep` on Optuna: a tiny sweep completes, resumes after a kill, two processes
share one journal without duplicate trials, and the same works on a real PostgreSQL
server that the test starts itself on loopback."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ci import missing, require_module

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "sweep-smoke.toml"


def icarus(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "icarus.cli", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)


def show(out: Path, *extra: str) -> dict:
    proc = icarus("sweep", "show", str(out), "--json", *extra)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.slow
def test_a_killed_sweep_resumes_where_it_stopped(tmp_path):
    """SIGKILL while trial 1 trains; the same command again fails that trial, retries it with
    the same parameters in the same run directory and completes the study; every trial is
    a run directory that `icarus eval --policy` flies."""
    out = tmp_path / "sweep"
    proc = subprocess.Popen([sys.executable, "-m", "icarus.cli", "sweep", str(SMOKE),
                             "--trials", "3", "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    # kill it while trial 1 trains, once it has written a checkpoint
    while time.time() < deadline and not list((out / "trial-1" / "checkpoints").glob("step_*")):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert (out / "trial-0" / "pilot.npz").is_file()
    again = icarus("sweep", str(SMOKE), "--trials", "3", "--out", str(out))
    assert again.returncode == 0, again.stderr
    trials = show(out)["trials"]
    states = [t["state"] for t in trials]
    assert states.count("COMPLETE") == 3 and states.count("FAIL") == 1, states
    retry = next(t for t in trials if t["retry_of"] is not None)
    killed = next(t for t in trials if t["number"] == retry["retry_of"])
    assert retry["params"] == killed["params"] and retry["run_dir"] == killed["run_dir"]
    # the finished sweep: three distinct parameter sets, importances, trials as runs
    report = show(out)
    done = [t for t in report["trials"] if t["state"] == "COMPLETE"]
    assert len({tuple(sorted(t["params"].items())) for t in done}) == 3
    assert set(report["importances"]) == {"train.learning_rate", "env.reward.gate_pass",
                                          "train.seed"}
    best = report["best"][0]
    run = Path(best["run_dir"])
    assert (run / "pilot.npz").is_file()
    assert f"seed = {best['params']['train.seed']}" in (run / "config.toml").read_text()
    flown = icarus("eval", "--policy", str(run), "--episodes", "2", "--quiet")
    assert flown.returncode == 0, flown.stderr


@pytest.mark.slow
def test_two_processes_share_one_journal_without_duplicate_trials(tmp_path):
    out = tmp_path / "sweep"
    procs = [subprocess.Popen([sys.executable, "-m", "icarus.cli", "sweep", str(SMOKE),
                               "--trials", "3", "--out", str(out)], cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
    trials = show(out)["trials"]
    assert [t["state"] for t in trials].count("COMPLETE") == 3
    numbers = [t["number"] for t in trials]
    dirs = [t["run_dir"] for t in trials]
    assert len(set(numbers)) == len(numbers) and len(set(dirs)) == len(dirs)
    # and the two workers did not propose the same parameters to each other
    assert len({tuple(sorted(t["params"].items())) for t in trials}) == len(trials)
    assert all((Path(d) / "pilot.npz").is_file() for d in dirs)


def _postgres_binaries() -> Path | None:
    for candidate in [shutil.which("initdb"), *sorted(Path("/usr/lib/postgresql").glob(
            "*/bin/initdb"))]:
        if candidate:
            return Path(candidate).resolve().parent
    return None


@pytest.fixture()
def postgres():
    """A PostgreSQL server on 127.0.0.1 in a temporary directory; its URL."""
    require_module("psycopg2", "psycopg2 (the PostgreSQL driver) is not installed")
    bin_dir = _postgres_binaries()
    if bin_dir is None:
        missing("no PostgreSQL server binaries (Debian package postgresql); .ci/run "
                    "installs it")
    import tempfile

    # a directory of its own under /tmp: pytest's tmp_path is private to this user
    data = Path(tempfile.mkdtemp(prefix="icarus-pg-"))
    os.chmod(data, 0o755)
    as_user: list[str] = []
    if os.geteuid() == 0:  # the server refuses to run as root: run it as postgres
        if shutil.which("runuser") is None:
            missing("running as root without runuser: cannot start PostgreSQL")
        shutil.chown(data, "postgres")
        as_user = ["runuser", "-u", "postgres", "--"]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    init = subprocess.run([*as_user, str(bin_dir / "initdb"), "-D", str(data / "db"), "-U",
                           "icarus", "--auth=trust"], capture_output=True, text=True)
    if init.returncode:
        missing(f"initdb failed: {init.stderr.strip().splitlines()[-1:]}")
    start = subprocess.run([*as_user, str(bin_dir / "pg_ctl"), "-D", str(data / "db"), "-w",
                            "-l", str(data / "log"), "-o",
                            f"-p {port} -k {data} -c listen_addresses=127.0.0.1", "start"],
                           capture_output=True, text=True)
    if start.returncode:
        missing(f"PostgreSQL did not start: {start.stderr.strip()[-200:]}")
    try:
        import psycopg2

        conn = psycopg2.connect(host="127.0.0.1", port=port, user="icarus", dbname="postgres")
        conn.autocommit = True
        conn.cursor().execute("CREATE DATABASE sweeps")
        conn.close()
        yield f"postgresql+psycopg2://icarus@127.0.0.1:{port}/sweeps"
    finally:
        subprocess.run([*as_user, str(bin_dir / "pg_ctl"), "-D", str(data / "db"), "-m",
                        "fast", "stop"], capture_output=True)
        shutil.rmtree(data, ignore_errors=True)


@pytest.mark.slow
def test_a_sweep_on_postgresql_shared_by_two_workers(tmp_path, postgres):
    out = tmp_path / "sweep"
    proc = icarus("sweep", str(SMOKE), "--trials", "3", "--jobs", "2", "--out", str(out),
                  "--storage", postgres, "--study", "pg-smoke")
    assert proc.returncode == 0, proc.stderr
    report = show(out, "--storage", postgres, "--study", "pg-smoke")
    assert [t["state"] for t in report["trials"]].count("COMPLETE") == 3
    assert not (out / "journal.log").exists()  # the database held the study
    assert len({t["run_dir"] for t in report["trials"]}) == len(report["trials"])
