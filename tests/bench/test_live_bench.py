"""bench/live_bench.py end to end on a tiny drive: one robot, a few frames, its own server."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench" / "live_bench.py"


def run_bench(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(BENCH), *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.slow  # renders 3 full-size frames and starts a server: about 30 s here
def test_one_robot_gets_a_pose_for_every_frame_the_server_did_not_drop(tmp_path):
    out = tmp_path / "live.json"
    done = run_bench(
        *("--robots", "1", "--fps", "5", "--seconds", "3", "--frames", "3"),
        *("--warmup-s", "0", "--cache-dir", str(tmp_path / "frames"), "--json", str(out)),
    )
    assert done.returncode == 0, done.stderr
    (step,) = json.loads(out.read_text())
    assert (step["robots"], step["fps"], step["pushed"], step["skipped"]) == (1, 5.0, 15, 0)
    assert step["refused"] == 0
    # the robot's count and the server's agree: a frame without a pose is one the server dropped
    assert step["unanswered"] == step["server_dropped"]
    assert 0 < step["p50_ms"] <= step["p95_ms"] <= step["p99_ms"] <= step["max_ms"]
    assert 0 < step["request_p50_ms"] <= step["request_p99_ms"]
    assert step["server_p50_ms"][0] is not None and step["server_p99_ms"][0] >= 0
    assert step["localized"] + step["server_dropped"] == 15
    assert step["server_cpu_s"] > 0
    assert step["cores"] >= 1 and len(step["load_before"]) == 3
    assert "| 1 x 5 | 15 (0) |" in done.stdout  # the markdown table's row


def test_bad_arguments_are_one_line_errors():
    done = run_bench("--robots", "one,2")
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        "live bench: error: --robots / --fps: expected comma-separated numbers, got 'one,2' / '30'"
    ]
    assert run_bench("--fps", "0").returncode == 1
