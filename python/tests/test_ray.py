"""The Ray executor on a local cluster (loopback, two worker CPUs): the same
results as the local executor, a killed worker survived, a failing stage
fails the run with its own error and keeps what was done.

Needs the demo-score binary (DEMO_SCORE_BIN; `make test-python` sets it).
About three minutes on 2 cores.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

# One definition of what no executor may change (and of a free port), shared
# with the soak of the same executor.
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
from ray_soak import comparable, free_port  # noqa: E402

BIN = os.environ.get("DEMO_SCORE_BIN")
pytestmark = pytest.mark.skipif(not BIN, reason="DEMO_SCORE_BIN not set (make test-python sets it)")
BENCH = [
    "--task", "gap-reach", "--scale", "smoke", "--mixture", "default",
    "--seeds", "2", "--methods", "base,demo-score-demos",
]  # fmt: skip


@pytest.fixture(scope="module")
def cluster():
    # ray.cluster_utils, not `ray start` / `ray stop --force`: shutting down
    # stops this cluster's own processes only, not every Ray on the machine.
    from ray.cluster_utils import Cluster

    head = {"num_cpus": 2, "gcs_server_port": free_port(), "include_dashboard": False}
    c = Cluster(initialize_head=True, head_node_args=head)
    try:
        yield c.address
    finally:
        c.shutdown()


def driver(command: str, address: str, args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "demo_score.ray", command, "--address", address, "--bin", BIN, "--", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def kill_worker_during(stage: str, out: Path, stop: threading.Event, killed: list) -> None:
    """SIGKILL the Ray worker running `stage` of a run under `out`, once."""
    while not stop.is_set() and not killed:
        for proc in Path("/proc").iterdir():
            try:
                args = (proc / "cmdline").read_bytes().split(b"\0")
                ppid = int((proc / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            argv = [a.decode(errors="replace") for a in args]
            if "--node" in argv and argv[argv.index("--node") + 1] == stage and str(out) in argv:
                time.sleep(1.0)  # mid-stage, not at its start
                os.kill(ppid, signal.SIGKILL)
                killed.append((ppid, " ".join(argv)))
                return
        time.sleep(0.2)


def test_bench_on_ray_equals_local_and_survives_a_killed_worker(cluster, tmp_path):
    local, remote = tmp_path / "local", tmp_path / "ray"
    subprocess.run([BIN, "bench", *BENCH, "--out", str(local)], check=True, capture_output=True)
    stop, killed = threading.Event(), []
    killer = threading.Thread(target=kill_worker_during, args=("base", remote, stop, killed))
    killer.start()
    d = driver("bench", cluster, [*BENCH, "--out", str(remote)])
    out, err = d.communicate(timeout=900)
    stop.set()
    killer.join()
    assert d.returncode == 0, err
    assert killed, "no base training was caught running"
    assert "| default | 1 | demo-score-demos |" in out
    # Where the time went, though every stage ran in its own process.
    assert "## Where the time went (2 run(s), from run.json)" in out, out
    assert "| train | 2 |" in out and "| base | 2 |" in out, out
    assert "stages done" in err
    a, b = comparable(local), comparable(remote)
    assert len(a["evals"]) == 4 and len(a["scores"]) == 2
    assert a == b
    # Resumable: a second run finds every stage done and changes nothing.
    d = driver("bench", cluster, [*BENCH, "--out", str(remote)])
    _, err = d.communicate(timeout=300)
    assert d.returncode == 0, err
    assert comparable(remote) == b


def test_a_failing_stage_fails_the_run_and_keeps_what_was_done(cluster, tmp_path):
    # 300 steps: no checkpoint's rollouts have both outcomes, so curation fails.
    out = tmp_path / "run"
    args = [
        "--task", "gap-reach", "--mixture", "wide=20,narrow=20", "--steps", "300",
        "--checkpoints", "2", "--rollouts", "10", "--eval-episodes", "4",
        "--methods", "base,demo-score-demos", "--out", str(out),
    ]  # fmt: skip
    d = driver("pipeline", cluster, args)
    _, err = d.communicate(timeout=300)
    assert d.returncode != 0
    assert "stage curate/demo-score failed" in err, err
    assert "both successful and failed rollouts" in err, err
    assert (out / "base").is_dir() and (out / "rollouts" / "step_0000300").is_dir()
    assert not (out / "results.json").exists()
