"""A soak of the Ray executor under faults (issue 41, item 4).

    .venv/bin/python tools/ray_soak.py --bin target/debug/demo-score --out runs/soak \
        --minutes 60 [--seed 0] [--json runs/soak/soak.json]

On a local cluster (a head with no CPUs and two worker nodes on loopback,
started by ``ray.cluster_utils.Cluster``) the same small ``bench`` runs first
undisturbed, then again and again in fresh folders for ``--minutes`` while a
bounded chaos loop injects, at random, one fault at a time:

- ``stage``: SIGKILL the Ray worker running a stage (its ``demo-score --node``
  child dies with it, DEMO_SCORE_EXIT_WITH_PARENT): Ray retries the stage;
- ``node``: remove a worker node without grace (every stage on it dies), and a
  fresh node joins a few seconds later;
- ``driver``: SIGKILL the driver (``python -m demo_score.ray bench``; Ray kills
  the tasks it owns) and start it again: it resumes from the stages on disk.

Every round must complete, and its records (results without wall times, every
evaluation's per-episode outcomes, every curation's scores) must equal the
undisturbed run's; nothing may be left behind: no ``demo-score`` process of the
round, no temporary (``.NAME.tmp-*``, ``.NAME.old-*``) and no lock
(``.NAME.lock``) under its folder. Prints, and writes to ``--json``, the faults
injected, the stage restarts seen, and each round's wall time against the
undisturbed one. Exits 1 on the first round that breaks a rule.

``python/tests/test_ray.py`` runs the short version (one round, one fault of
each kind) in ``make test``.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional

def bench_args(seeds: int) -> list[str]:
    return [
        "--task", "gap-reach", "--scale", "smoke", "--mixture", "default",
        "--seeds", str(seeds), "--methods", "base,demo-score-demos,random",
    ]  # fmt: skip


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]

FAULTS = ("stage", "node", "driver")


@dataclass
class Round:
    index: int
    out: str
    wall_s: float
    faults: list[str] = field(default_factory=list)
    driver_starts: int = 1
    stage_processes: int = 0
    stage_restarts: int = 0
    identical: bool = False
    left_behind: list[str] = field(default_factory=list)


def comparable(root: Path) -> dict:
    """What no executor or fault may change: every result but wall times,
    every evaluation's per-episode outcomes, every curation's scores."""
    results = sorted(root.glob("*/*/results.json"))
    if len(results) != 1:
        raise RuntimeError(f"{root}: expected one results.json, found {len(results)}")
    r = json.loads(results[0].read_text())
    for row in r["rows"]:
        for k in ("train_seconds", "eval_seconds"):
            row["result"].pop(k, None)
    base = results[0].parent
    evals = {
        str(p.relative_to(base)): json.loads(p.read_text())["outcomes"]
        for p in sorted(base.glob("*/seed*/eval/*.json"))
    }
    scores = {
        str(p.relative_to(base)): json.loads(p.read_text())["demos"]
        for p in sorted(base.glob("*/seed*/curate/*/scores.json"))
    }
    return {"results": r, "evals": evals, "scores": scores}


def stage_processes(out: Path) -> dict[int, tuple[int, str]]:
    """PID -> (parent PID, node id) of every running ``demo-score --node`` under ``out``."""
    found = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            argv = [a.decode(errors="replace") for a in (proc / "cmdline").read_bytes().split(b"\0")]
            ppid = int((proc / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        if "--node" in argv and str(out) in argv:
            i = argv.index("--node")
            if i + 1 < len(argv):
                run = argv[argv.index("--run") + 1] if "--run" in argv else ""
                found[int(proc.name)] = (ppid, f"{run}:{argv[i + 1]}")
    return found


def left_behind(out: Path) -> list[str]:
    """Temporaries, locks and processes a finished round must not leave."""
    bad = [
        str(p)
        for p in out.rglob(".*")
        if ".tmp-" in p.name or ".old-" in p.name or p.name.endswith(".lock")
    ]
    bad += [f"process {pid} ({node})" for pid, (_, node) in stage_processes(out).items()]
    return bad


class Soak:
    def __init__(self, binary: str, bench: list[str], seed: int, retries: int, log):
        from ray.cluster_utils import Cluster

        self.binary, self.bench, self.retries, self.log = binary, bench, retries, log
        self.rng = random.Random(seed)
        # The head takes no stages, so killing a worker node kills stages.
        head = {"num_cpus": 0, "gcs_server_port": free_port(), "include_dashboard": False}
        self.cluster = Cluster(initialize_head=True, head_node_args=head)
        self.workers = [self.cluster.add_node(num_cpus=2) for _ in range(2)]
        self.cluster.wait_for_nodes()

    def close(self) -> list[str]:
        """Shut the cluster down; returns its processes still alive after."""
        session = os.path.basename(self.cluster.head_node.get_session_dir_path())
        self.cluster.shutdown()
        time.sleep(2.0)
        alive = []
        for proc in Path("/proc").iterdir():
            try:
                cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if proc.name.isdigit() and session in cmd:
                alive.append(f"process {proc.name}: {cmd[:120]}")
        return alive

    def start_driver(self, out: Path) -> subprocess.Popen:
        cmd = [
            sys.executable, "-m", "demo_score.ray", "bench", "--address", self.cluster.address,
            "--bin", self.binary, "--retries", str(self.retries), "--", *self.bench, "--out", str(out),
        ]  # fmt: skip
        return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def inject(self, kind: str, out: Path, driver: subprocess.Popen) -> Optional[str]:
        """One fault; returns what was done, or None if there was nothing to hit."""
        if kind == "stage":
            running = stage_processes(out)
            if not running:
                return None
            pid, (ppid, node) = self.rng.choice(sorted(running.items()))
            try:
                os.kill(ppid, signal.SIGKILL)
            except ProcessLookupError:
                return None
            return f"stage: killed the Ray worker {ppid} running {node}"
        if kind == "node":
            victim = self.rng.choice(self.workers)
            self.cluster.remove_node(victim, allow_graceful=False)
            self.workers.remove(victim)
            time.sleep(self.rng.uniform(2, 6))
            self.workers.append(self.cluster.add_node(num_cpus=2))
            self.cluster.wait_for_nodes()
            return "node: removed a worker node, a fresh one joined"
        if kind == "driver":
            driver.send_signal(signal.SIGKILL)
            driver.wait()
            return "driver: killed"
        raise ValueError(kind)

    def round(self, index: int, out: Path, schedule: list[tuple[float, str]]) -> Round:
        """One bench under the faults of `schedule` ((seconds after start, kind), in order);
        a fault with nothing to hit yet waits for the next poll."""
        started = time.time()
        r = Round(index=index, out=str(out), wall_s=0.0)
        seen: dict[int, str] = {}
        driver = self.start_driver(out)
        pending = list(schedule)
        while True:
            for pid, (_, node) in stage_processes(out).items():
                seen.setdefault(pid, node)
            if pending and time.time() - started >= pending[0][0]:
                what = self.inject(pending[0][1], out, driver)
                if what:
                    pending.pop(0)
                    r.faults.append(what)
                    self.log(f"[soak] round {index}: {what}")
                    if what.startswith("driver"):
                        time.sleep(self.rng.uniform(1, 4))
                        driver = self.start_driver(out)
                        r.driver_starts += 1
            code = driver.poll()
            if code is not None:
                err = driver.stderr.read() if driver.stderr else ""
                if code != 0:
                    raise RuntimeError(f"round {index}: the driver exited {code}:\n{err[-3000:]}")
                if not pending:
                    break
                # Finished before its faults: the rest have nothing to hit.
                r.faults += [f"{k}: not injected (the bench had finished)" for _, k in pending]
                break
            time.sleep(0.2)
        r.wall_s = round(time.time() - started, 1)
        nodes = {}
        for node in seen.values():
            nodes[node] = nodes.get(node, 0) + 1
        r.stage_processes = len(seen)
        r.stage_restarts = sum(n - 1 for n in nodes.values())
        time.sleep(1.0)  # killed stages' processes to be reaped
        r.left_behind = left_behind(out)
        return r


def chaos_schedule(rng: random.Random, expect_s: float, faults: Optional[list[str]]) -> list:
    """Bounded chaos: 1-3 faults (or the given ones) at random times within
    the first 70% of an undisturbed round, at least 5 s apart, so that each
    lands while stages run and a stage is retried only a few times."""
    kinds = faults if faults is not None else [rng.choice(FAULTS) for _ in range(rng.randint(1, 3))]
    times = sorted(rng.uniform(0.1, 0.7) * expect_s for _ in kinds)
    for i in range(1, len(times)):
        times[i] = max(times[i], times[i - 1] + 5.0)
    return list(zip(times, kinds))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bin", required=True, help="the demo-score binary")
    ap.add_argument("--out", required=True, type=Path, help="a new folder for the rounds")
    ap.add_argument("--minutes", type=float, default=60.0, help="chaos for at least this long")
    ap.add_argument("--rounds", type=int, default=None, help="or exactly this many chaos rounds")
    ap.add_argument("--faults", default=None, help="each round's faults, e.g. stage,node,driver (default: random)")
    ap.add_argument("--seed", type=int, default=0, help="the chaos loop's seed")
    ap.add_argument("--bench-seeds", type=int, default=2, help="the bench's --seeds (default 2)")
    ap.add_argument("--retries", type=int, default=5, help="the driver's --retries")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here too")
    a = ap.parse_args(argv)
    if a.out.exists() and any(a.out.iterdir()):
        ap.error(f"--out {a.out} is not empty")
    a.out.mkdir(parents=True, exist_ok=True)
    log = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    binary = os.path.abspath(a.bin)
    root = a.out.resolve()
    faults = a.faults.split(",") if a.faults else None
    if faults and any(f not in FAULTS for f in faults):
        ap.error(f"--faults: each of {', '.join(FAULTS)}")
    bench = bench_args(a.bench_seeds)
    soak = Soak(binary, bench, a.seed, a.retries, log)
    summary: dict = {"bench": bench, "seed": a.seed, "minutes": a.minutes, "rounds": []}
    code = 0
    try:
        t0 = time.time()
        ref = soak.round(0, root / "undisturbed", [])
        reference = comparable(root / "undisturbed")
        ref.identical = True
        summary["undisturbed"] = asdict(ref)
        log(f"[soak] undisturbed: {ref.wall_s:.0f} s")
        chaos_started = time.time()
        i = 1
        while (a.rounds is None and time.time() - chaos_started < a.minutes * 60) or (
            a.rounds is not None and i <= a.rounds
        ):
            out = root / f"round{i:03d}"
            r = soak.round(i, out, chaos_schedule(soak.rng, ref.wall_s, faults))
            r.identical = comparable(out) == reference
            summary["rounds"].append(asdict(r))
            log(
                f"[soak] round {i}: {r.wall_s:.0f} s, {len(r.faults)} faults, "
                f"{r.driver_starts} driver starts, {r.stage_restarts} stage restarts, "
                f"identical={r.identical}, left behind: {r.left_behind or 'nothing'}"
            )
            if not r.identical or r.left_behind:
                code = 1
                break
            i += 1
        rounds = summary["rounds"]
        injected = [f.split(":")[0] for r in rounds for f in r["faults"] if "not injected" not in f]
        summary["totals"] = {
            "chaos_minutes": round((time.time() - chaos_started) / 60, 1),
            "all_minutes": round((time.time() - t0) / 60, 1),
            "rounds": len(rounds),
            "faults": {k: injected.count(k) for k in FAULTS},
            "stage_restarts": sum(r["stage_restarts"] for r in rounds),
            "driver_restarts": sum(r["driver_starts"] - 1 for r in rounds),
            "mean_round_s": round(sum(r["wall_s"] for r in rounds) / max(1, len(rounds)), 1),
            "undisturbed_s": ref.wall_s,
            "all_identical": all(r["identical"] for r in rounds),
            "nothing_left_behind": not any(r["left_behind"] for r in rounds),
        }
    except Exception as e:  # a round that failed is the soak's finding
        summary["error"] = str(e)
        log(f"[soak] FAILED: {e}")
        code = 1
    finally:
        ray_left = soak.close()
    orphans = left_behind(root) + ray_left
    summary["after_shutdown_left_behind"] = orphans
    if orphans:
        code = 1
    text = json.dumps(summary, indent=1)
    if a.json:
        a.json.write_text(text + "\n")
    print(json.dumps(summary.get("totals", summary.get("error")), indent=1))
    return code


if __name__ == "__main__":
    sys.exit(main())
