"""Several robots pushing JPEG frames at once: frames localized, dropped, CPU per process.

    python bench/runs_bench.py --frames DIR [--rig R --floor F] [--runs 2] [--rate 30]
                               [--seconds 20] [--in-process]

DIR holds the frames to push (``*.jpg``, sorted; pushed in a loop) and, unless given,
``rig.yaml`` / ``floor.yaml`` beside it (``DIR/..``).  The server runs in a subprocess
(``--serve``, uvicorn on 127.0.0.1), so the pushing robots (threads of this process, one
HTTP client each, at ``--rate`` frames/s) never share its interpreter.  ``--in-process``
gives the server the localizer in each run's worker thread (as before one process per
run); the default is the server's own: a localizer process per run.

Printed per run: frames pushed, localized, dropped by the run (the one-frame mailbox and the
push queue), the server's mean localizer latency; then the CPU seconds of the server process
and of its localizer processes, the /health answer time while every run is busy (p50, p99,
max), and the load average before and after.  (Push-to-browser latency: bench/live_bench.py.)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import numpy as np


def serve(port: int, data_dir: str, in_process: bool) -> None:
    import uvicorn

    from groundgazer.localize import Localizer
    from server.app import create_app
    from server.settings import Settings

    factory = (lambda rig, floor: Localizer(rig, floor)) if in_process else None
    app = create_app(
        Settings(data_dir=Path(data_dir), viser_enabled=False, max_active_runs=8),
        localizer_factory=factory,
    )
    uvicorn.run(app, host="127.0.0.1", port=port, log_level="warning")


def cpu_s(pid: int) -> float:
    """utime + stime of a process, seconds (/proc/PID/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def children(pid: int) -> list[int]:
    """The descendants of ``pid`` (localizer processes are children of the fork server)."""
    direct = _direct_children(pid)
    return direct + [grandchild for child in direct for grandchild in children(child)]


def _direct_children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(stat[1]) == pid:
                found.append(int(entry.name))
    return found


def robot(
    client: httpx.Client, run_id: int, frames: list[bytes], rate: float, seconds: float, out: dict
) -> None:
    period, start = 1.0 / rate, time.monotonic()
    pushed = refused = 0
    k = 0
    while (now := time.monotonic()) - start < seconds:
        due = start + k * period
        if due > now:
            time.sleep(due - now)
        response = client.post(
            f"/api/push/{run_id}/frames",
            params={"t": 1 + k * period},
            content=frames[k % len(frames)],
            headers={"content-type": "image/jpeg"},
        )
        pushed += response.status_code == 202
        refused += response.status_code != 202
        k += 1
    out.update(
        pushed=pushed, refused=refused, behind_s=max(0.0, time.monotonic() - start - seconds)
    )


def main() -> None:
    from groundgazer.tuning import tune_process

    tune_process()  # as the command line runs (one BLAS thread, buffers reused)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", required=False)
    parser.add_argument("--rig")
    parser.add_argument("--floor")
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--rate", type=float, default=30.0)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--in-process", action="store_true")
    parser.add_argument("--serve", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--data-dir", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.serve:
        serve(args.serve, args.data_dir, args.in_process)
        return
    folder = Path(args.frames)
    rig = args.rig or str(folder.parent / "rig.yaml")
    floor = args.floor or str(folder.parent / "floor.yaml")
    frames = [p.read_bytes() for p in sorted(folder.glob("*.jpg"))]
    if not frames:
        raise SystemExit(f"{folder}: no *.jpg frames")
    import tempfile

    from server.testing import free_port

    port = free_port()
    data_dir = tempfile.mkdtemp(prefix="gg-runs-bench-")
    command = [sys.executable, __file__, "--serve", str(port), "--data-dir", data_dir]
    if args.in_process:
        command.append("--in-process")
    server = subprocess.Popen(command)
    load_before = os.getloadavg()
    try:
        base = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"{base}/health").status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise SystemExit("the server did not start")
            time.sleep(0.2)
        clients = [httpx.Client(base_url=base, timeout=30) for _ in range(args.runs)]
        run_ids = []
        created = time.monotonic()
        for client in clients:
            response = client.post("/api/runs", json={"source": "push", "rig": rig, "floor": floor})
            response.raise_for_status()
            run_ids.append(response.json()["id"])
        # one frame each first: the localizers get ready (imports, building it) before the clock
        for client, run_id in zip(clients, run_ids, strict=True):
            client.post(f"/api/push/{run_id}/frames", params={"t": 0}, content=frames[0])
        ready_by = time.monotonic() + 180
        while not all(clients[0].get(f"/api/runs/{r}").json()["frames"] >= 1 for r in run_ids):
            if time.monotonic() > ready_by:
                raise SystemExit("the runs did not localize their first frame within 180 s")
            time.sleep(0.2)
        ready_s = time.monotonic() - created
        frames_before = {r: clients[0].get(f"/api/runs/{r}").json()["frames"] for r in run_ids}
        cpu_before = {pid: cpu_s(pid) for pid in [server.pid, *children(server.pid)]}
        results: list[dict] = [{} for _ in run_ids]
        threads = [
            threading.Thread(target=robot, args=(c, r, frames, args.rate, args.seconds, out))
            for c, r, out in zip(clients, run_ids, results, strict=True)
        ]
        started = time.monotonic()
        for thread in threads:
            thread.start()
        health_ms = []
        with httpx.Client(base_url=base, timeout=30) as probe:
            while any(t.is_alive() for t in threads):
                t0 = time.perf_counter()
                probe.get("/health")
                health_ms.append((time.perf_counter() - t0) * 1000)
                time.sleep(0.2)
        for thread in threads:
            thread.join()
        elapsed = time.monotonic() - started
        time.sleep(1.0)  # the last frames localized
        stats = [clients[0].get(f"/api/runs/{r}").json() for r in run_ids]
        pids = [server.pid, *children(server.pid)]
        cpu = {pid: cpu_s(pid) - cpu_before.get(pid, 0.0) for pid in pids}
        for r in run_ids:
            clients[0].post(f"/api/runs/{r}/stop")
    finally:
        server.terminate()
        server.wait(30)
    mode = "in-process (worker threads)" if args.in_process else "a localizer process per run"
    print(
        f"{args.runs} runs x {args.rate:g} frames/s for {args.seconds:g} s, {mode}; {len(frames)} frames of {folder}"
    )
    print(f"  first frame of every run localized {ready_s:.1f} s after the runs were created")
    for run, out in zip(stats, results, strict=True):
        live = run.get("live") or {}
        done = run["frames"] - frames_before[run["id"]]
        print(
            f"  run {run['id']}: pushed {out['pushed']} ({out['pushed'] / elapsed:.1f}/s), "
            f"localized {done} ({done / elapsed:.1f}/s), dropped {run['dropped']}, "
            f"localizer latency {live.get('latency_ms', float('nan')):.1f} ms mean, pusher behind {out['behind_s']:.1f} s"
        )
    server_cpu = cpu.pop(server.pid)
    print(
        f"  CPU s: server {server_cpu:.1f}, its children {json.dumps({p: round(c, 1) for p, c in cpu.items()})} over {elapsed:.1f} s"
    )
    h = np.array(health_ms)
    print(
        f"  /health while busy: p50 {np.percentile(h, 50):.1f} ms, p99 {np.percentile(h, 99):.1f} ms, max {h.max():.1f} ms ({h.size} probes)"
    )
    print(f"  load average before {load_before[0]:.2f}, after {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
