"""Run demo-score's stage graph on a Ray cluster.

    python -m demo_score.ray pipeline [--address ADDR] [--bin PATH] -- PIPELINE_ARGS...
    python -m demo_score.ray bench    [--address ADDR] [--bin PATH] -- BENCH_ARGS...

The arguments after ``--`` are exactly ``demo-score pipeline`` / ``demo-score
bench``'s. The driver asks the binary for the plan (``--plan``: every run's
stage graph), submits each node — base training, each checkpoint's rollouts,
each curation, each method's training and evaluation, the report — as a Ray
task with the CPUs (and, where the cluster has them, the GPU) the node
declares, once the nodes it depends on have finished, and runs it as
``demo-score ... --node ID`` in the shared run folder. A node whose output
exists is skipped by the binary, as in a local run, so a stopped run resumes.
``bench`` ends with ``--aggregate-only``, writing the tables the local
executor writes.

Every machine of the cluster needs the same ``demo-score`` binary (``--bin``,
``$DEMO_SCORE_BIN``, or ``demo-score`` on ``PATH``) and the run folder at the
same path (a shared filesystem). A worker killed mid-stage makes Ray retry the
stage (``--retries``); a stage that fails — bad input, say — fails the run with
the stage's own error, and the stages already done stay on disk.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Optional, Sequence


class StageFailed(RuntimeError):
    """A stage's process exited non-zero; the message carries its stderr."""

    def __init__(self, node: str, code: int, stderr: str):
        # The fields are the args, so the exception pickles (Ray ships it).
        super().__init__(node, code, stderr)
        self.node, self.code, self.stderr = node, code, stderr

    def __str__(self) -> str:
        tail = "\n".join(self.stderr.strip().splitlines()[-15:])
        return f"stage {self.node} failed (exit {self.code}):\n{tail}"


@dataclass(frozen=True)
class Node:
    """One task: a node of one run's stage graph."""

    key: str  # unique across runs: "RUN:ID" for bench, "ID" for pipeline
    run: Optional[str]  # bench: MIXTURE/seedS
    id: str
    after: tuple[str, ...]  # keys
    cpus: int
    gpu: bool


def find_binary(given: Optional[str]) -> str:
    b = given or os.environ.get("DEMO_SCORE_BIN") or shutil.which("demo-score")
    if not b:
        raise SystemExit(
            "demo_score.ray: no demo-score binary: give --bin PATH, set DEMO_SCORE_BIN, "
            "or put demo-score on PATH"
        )
    return os.path.abspath(b)


def plan(binary: str, command: str, args: Sequence[str]) -> list[Node]:
    """The nodes of every run, from ``demo-score COMMAND ARGS --plan``."""
    p = subprocess.run([binary, command, *args, "--plan"], capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"demo-score {command} --plan failed:\n{p.stderr.strip()}")
    raw = json.loads(p.stdout)
    graphs = [(None, raw)] if command == "pipeline" else [(r["run"], r["graph"]) for r in raw["runs"]]
    nodes = []
    for run, graph in graphs:
        key = (lambda i: f"{run}:{i}") if run else (lambda i: i)
        for n in graph["nodes"]:
            nodes.append(
                Node(
                    key=key(n["id"]),
                    run=run,
                    id=n["id"],
                    after=tuple(key(a) for a in n["after"]),
                    cpus=int(n["resources"]["cpus"]),
                    gpu=bool(n["resources"]["gpu"]),
                )
            )
    return nodes


def _stage_env() -> dict[str, str]:
    env = dict(os.environ)
    # Ray sets OMP_NUM_THREADS per worker; demo-score sets its own thread
    # counts from the run's config, as in a local run, so results agree.
    env.pop("OMP_NUM_THREADS", None)
    env["DEMO_SCORE_EXIT_WITH_PARENT"] = "1"
    return env


def run_stage(binary: str, command: str, args: Sequence[str], node: Node, *_deps) -> str:
    """A Ray task: run one node; returns its stdout."""
    cmd = [binary, command, *args]
    if node.run is not None:
        cmd += ["--run", node.run]
    cmd += ["--node", node.id]
    p = subprocess.run(cmd, capture_output=True, text=True, env=_stage_env())
    if p.returncode != 0:
        raise StageFailed(node.key, p.returncode, p.stderr)
    return p.stdout


def execute(
    command: str,
    args: Sequence[str],
    *,
    address: Optional[str] = None,
    binary: Optional[str] = None,
    retries: int = 3,
    log=lambda line: print(line, file=sys.stderr, flush=True),
) -> str:
    """Run the plan on Ray; returns what the local command would print last
    (the bench's table, or the pipeline's summary). Raises StageFailed."""
    import ray

    binary = find_binary(binary)
    nodes = plan(binary, command, args)
    if address:
        ray.init(address=address, log_to_driver=False)
    elif not ray.is_initialized():
        ray.init(log_to_driver=False)
    try:
        # A task runs on one node: a stage asking for more CPUs than the
        # largest node has would wait forever, so it gets that node's count.
        alive = [n["Resources"] for n in ray.nodes() if n.get("Alive")]
        max_cpus = max([1, *(int(r.get("CPU", 0)) for r in alive)])
        gpus = any(r.get("GPU", 0) > 0 for r in alive)
        task = ray.remote(run_stage)
        refs: dict[str, object] = {}
        key_of: dict[object, str] = {}
        for n in nodes:
            opts = dict(
                num_cpus=min(n.cpus, max_cpus),
                num_gpus=1 if (n.gpu and gpus) else 0,
                max_retries=retries,
                retry_exceptions=False,
            )
            deps = [refs[a] for a in n.after if a in refs]
            ref = task.options(**opts).remote(binary, command, list(args), n, *deps)
            refs[n.key] = ref
            key_of[ref] = n.key
        done: set[str] = set()
        outputs: dict[str, str] = {}
        pending = list(refs.values())
        by_key = {n.key: n for n in nodes}
        started = time.time()
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for r in ready:
                k = key_of[r]
                try:
                    outputs[k] = ray.get(r)
                except Exception as e:  # a stage's failure ends the run
                    cause = getattr(e, "cause", None)
                    for p in pending:
                        ray.cancel(p, force=True)
                    if isinstance(cause, StageFailed):
                        raise cause from None
                    raise
                done.add(k)
            waiting = sum(1 for p in pending if not all(a in done for a in by_key[key_of[p]].after))
            log(
                f"[ray] {len(done)}/{len(nodes)} stages done, {len(pending) - waiting} running or "
                f"queued, {waiting} waiting ({time.time() - started:.0f} s): {k}"
            )
        if command == "bench":
            p = subprocess.run(
                [binary, "bench", *args, "--aggregate-only"], capture_output=True, text=True
            )
            if p.returncode != 0:
                raise StageFailed("aggregate", p.returncode, p.stderr)
            return p.stdout
        report = [n.key for n in nodes if n.id == "report"]
        return outputs.get(report[-1], "") if report else ""
    finally:
        ray.shutdown()


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m demo_score.ray",
        description="Run `demo-score pipeline` or `demo-score bench` on a Ray cluster, one task per stage.",
        usage="%(prog)s {pipeline,bench} [--address ADDR] [--bin PATH] [--retries N] -- ARGS...",
    )
    ap.add_argument("command", choices=["pipeline", "bench"])
    ap.add_argument("--address", help="the cluster (ray start's address); default: a local Ray")
    ap.add_argument("--bin", help="the demo-score binary (same path on every machine)")
    ap.add_argument(
        "--retries", type=int, default=3, help="retries of a stage whose worker died (default 3)"
    )
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--" not in argv:
        ap.error("give demo-score's own arguments after --")
    cut = argv.index("--")
    a = ap.parse_args(argv[:cut])
    rest = argv[cut + 1 :]
    try:
        out = execute(a.command, rest, address=a.address, binary=a.bin, retries=a.retries)
    except StageFailed as e:
        print(f"demo_score.ray: {e}", file=sys.stderr)
        return 2 if e.code == 2 else 1
    sys.stdout.write(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
