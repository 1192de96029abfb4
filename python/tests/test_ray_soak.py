"""The short version of the Ray soak (tools/ray_soak.py): one bench round
under one fault of each kind — a killed stage worker, a removed worker node, a
killed and restarted driver — on a local cluster of a head and two worker
nodes, against the same bench undisturbed. The round must complete with the
same records and leave no process, temporary or lock behind.

Needs the demo-score binary (DEMO_SCORE_BIN; `make test-python` sets it).
About three minutes on 2 cores.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BIN = os.environ.get("DEMO_SCORE_BIN")
pytestmark = pytest.mark.skipif(not BIN, reason="DEMO_SCORE_BIN not set (make test-python sets it)")
SOAK = Path(__file__).resolve().parents[2] / "tools" / "ray_soak.py"


def test_one_round_under_every_fault_completes_with_the_undisturbed_records(tmp_path):
    out, figures = tmp_path / "soak", tmp_path / "soak.json"
    cmd = [
        sys.executable, str(SOAK), "--bin", BIN, "--out", str(out), "--rounds", "1",
        "--faults", "stage,driver,node", "--bench-seeds", "1", "--json", str(figures),
    ]  # fmt: skip
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-4000:]
    s = json.loads(figures.read_text())
    assert "error" not in s, s["error"]
    (r,) = s["rounds"]
    assert r["identical"] and not r["left_behind"], r
    # Every fault hit something: the round outlasted them.
    assert not [f for f in r["faults"] if "not injected" in f], r["faults"]
    assert s["totals"]["faults"] == {"stage": 1, "node": 1, "driver": 1}
    assert r["driver_starts"] == 2
    assert not s["after_shutdown_left_behind"]
