"""The batch benchmark runs as a user runs it (``--quick``), and what it reports holds: the threads
engine's answers are the serial engine's bit for bit (the serial engine's own are checked against
one solve() per entry and Pinocchio's poses in test_batch.py), warm workers build nothing, and the
data set reaches its poses by the benchmark's own test (optas's forward kinematics, itself checked
against Pinocchio and PyBullet in test_models_kinematics.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks" / "cases"


def test_batch_benchmark_quick(tmp_path):
    out = tmp_path / "batch.json"
    subprocess.run([sys.executable, str(BENCHMARKS / "batch_ik.py"), "--quick", "--pairs", "1", "--json", str(out)],
                   check=True, capture_output=True, timeout=600)
    report = json.loads(out.read_text())
    assert report["targets"] == 400 and report["threads_identical"]
    warm = report["processes ×2 warm, chunk 256"]
    assert warm["solved"] >= 0.95 and warm["retries"] == 0
    assert sorted(warm["builds"].values()) == [0, 0]  # built in the warm-up batch, none since
    assert report["dataset"]["reached"] >= 0.99
