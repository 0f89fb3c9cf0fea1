"""Demo benchmark: how soon ``groundgazer demo`` on an empty data dir shows poses at camera rate.

    .venv/bin/python bench/demo_bench.py [--seconds 30] [--cpu-frames 8] [--keep DIR]

1. Starts ``groundgazer demo`` (a real uvicorn, default settings: preset paper, 240 frames,
   1920x1200, drafts first) on a fresh temporary data dir, as a user runs it, and listens on
   ``/ws/poses`` (the newest running run) as the dashboard does.  Every pose message is
   stamped with its arrival time since the command was started.  Reports the time to the
   banner, to /health, to the first pose, and to the end of the first one-second window with
   at least 8 poses (the drive's 8.33 frames/s), and poses per second over ``--seconds``
   (and per 5 s).
2. The poses' accuracy: the stored pose history (``/api/runs/{id}/poses``) against the
   simulator's truth (frame k of the looping drive is frame k mod 240), anchored poses only.
3. CPU per frame (``time.process_time`` in this process, one OpenCV thread, median of
   ``--cpu-frames``): a draft (render + the cache's JPEG + decode + enlarge) and a full frame
   (render + JPEG), what the demo's worker process spends per frame, independent of load.

The machine's load average is printed before and after: the demo shares the cores.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from server.testing import free_port  # noqa: E402

RATE_POSES_PER_S = 8  # the drive's 8.33 frames/s, as whole poses in a one-second window


def first_camera_rate_s(arrivals_s: list[float], *, window_s: float = 1.0) -> float | None:
    """End of the first window of ``window_s`` holding at least RATE_POSES_PER_S arrivals."""
    times = sorted(arrivals_s)
    for i in range(RATE_POSES_PER_S - 1, len(times)):
        if times[i] - times[i - RATE_POSES_PER_S + 1] <= window_s:
            return times[i]
    return None


def tree_cpu_s(pid: int) -> tuple[float, float]:
    """CPU seconds (user + system) so far of process ``pid`` and of its live children (Linux /proc)."""
    tick = os.sysconf("SC_CLK_TCK")

    def stat(path: Path) -> list[str] | None:
        try:
            text = path.read_text()
        except OSError:
            return None
        return text[text.rindex(")") + 2 :].split()  # the fields after "pid (comm)"

    own = stat(Path(f"/proc/{pid}/stat"))
    children = 0.0
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (fields := stat(entry / "stat")) and fields[1] == str(pid):
            children += (int(fields[11]) + int(fields[12])) / tick
    return ((int(own[11]) + int(own[12])) / tick if own else 0.0), children


def listen(url: str, arrivals: list[float], poses: list[dict], started: float, stop) -> None:
    """Collect pose messages from ``/ws/poses`` until ``stop`` is set (reconnects if refused)."""
    from websockets.sync.client import connect

    while not stop.is_set():
        try:
            with connect(url, open_timeout=5) as ws:
                while not stop.is_set():
                    try:
                        message = json.loads(ws.recv(timeout=0.5))
                    except TimeoutError:
                        continue
                    if message.get("type") == "pose":
                        arrivals.append(time.monotonic() - started)
                        poses.append(message)
        except (OSError, TimeoutError):
            time.sleep(0.1)
        except Exception:  # websockets' own errors (InvalidStatus before the run exists, closed)
            time.sleep(0.1)


def run_demo(seconds: float, data_dir: Path) -> dict:
    port, viser_port = free_port(), free_port()
    command = [sys.executable, "-m", "groundgazer", "demo", "--port", str(port)]
    command += ["--viser-port", str(viser_port), "--data-dir", str(data_dir)]
    base = f"http://127.0.0.1:{port}"
    started = time.monotonic()
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    arrivals: list[float] = []
    poses: list[dict] = []
    stop = threading.Event()
    result: dict = {}
    cpu_samples: list[tuple[float, float, float]] = []  # (s since start, demo CPU s, children's)

    def sample_cpu() -> None:
        while process.poll() is None and not stop.is_set():
            cpu_samples.append((time.monotonic() - started, *tree_cpu_s(process.pid)))
            time.sleep(0.25)

    threading.Thread(target=sample_cpu, daemon=True).start()
    result["cpu_samples"] = cpu_samples
    try:
        assert process.stdout is not None
        banner = [process.stdout.readline() for _ in range(3)]
        result["banner_s"] = time.monotonic() - started
        result["banner"] = "".join(banner).rstrip()
        output: list[str] = []  # drained, or the server blocks on a full pipe
        threading.Thread(target=lambda: output.extend(process.stdout), daemon=True).start()
        while True:
            try:
                if httpx.get(f"{base}/health", timeout=2).json().get("runs_active") == 1:
                    break
            except httpx.TransportError:
                pass
            if process.poll() is not None or time.monotonic() - started > max(120, seconds):
                raise RuntimeError("the demo did not come up")
            time.sleep(0.05)
        result["health_s"] = time.monotonic() - started
        ws_url = f"ws://127.0.0.1:{port}/ws/poses"
        listener = threading.Thread(
            target=listen, args=(ws_url, arrivals, poses, started, stop), daemon=True
        )
        listener.start()
        while time.monotonic() - started < seconds:
            time.sleep(0.2)
        stop.set()
        listener.join(5)
        run = httpx.get(f"{base}/api/runs").json()["data"][0]
        result["stored"] = httpx.get(
            f"{base}/api/runs/{run['id']}/poses", params={"limit": 100_000}
        ).json()["data"]
    finally:
        process.terminate()
        process.communicate(timeout=60)
    result["arrivals"] = arrivals
    result["poses"] = poses
    return result


def accuracy(stored: list[dict], frames: int) -> dict:
    """Errors of the anchored stored poses against the demo drive's truth (mm, deg)."""
    from groundgazer.geometry import wrap_deg
    from groundgazer.sim import Simulator, preset

    sim = Simulator(preset("paper"), seed=0, frames=frames)
    errors = []
    for pose in stored:
        if pose["x_m"] is None or not pose.get("anchored", True):
            continue
        truth = sim.truth(pose["frame"] % frames)
        errors.append(
            (
                abs(pose["x_m"] - truth.x_m) * 1000,
                abs(pose["y_m"] - truth.y_m) * 1000,
                abs(wrap_deg(pose["theta_deg"] - truth.theta_deg)),
            )
        )
    e = np.array(errors) if errors else np.zeros((0, 3))
    with_pose = sum(p["x_m"] is not None for p in stored)
    return {
        "frames": len(stored),
        "with_pose": with_pose,
        "anchored": len(errors),
        "mae": e.mean(axis=0) if len(e) else None,
        "max": e.max(axis=0) if len(e) else None,
    }


def cpu_per_frame(count: int) -> dict[str, float]:
    """Median CPU seconds per frame of each step: the worker's draft (render + JPEG) and full
    frame (render + JPEG); the server's part of a draft frame (decode + enlarge) and localizing."""
    import cv2

    from groundgazer.localize import Localizer
    from groundgazer.sim import Simulator, preset
    from groundgazer.sim.draft import draft_config, enlarged

    cv2.setNumThreads(1)
    full = Simulator(preset("paper"), seed=0, frames=240)
    draft = Simulator(draft_config(full.cfg), seed=0, frames=240)
    full.render(0), draft.render(0)  # the rays are computed once per camera
    localizer = Localizer(full.rig, full.floor)
    quality = [cv2.IMWRITE_JPEG_QUALITY, 95]
    names = (
        "worker: draft render + JPEG",
        "server: draft decode + enlarge",
        "server: localize",
        "worker: full render + JPEG",
    )
    steps: dict[str, list[float]] = {name: [] for name in names}
    clock = time.process_time
    for k in range(count):
        marks = [clock()]
        data = cv2.imencode(".jpg", draft.render(k), quality)[1]
        marks.append(clock())
        image = enlarged(cv2.imdecode(data, cv2.IMREAD_COLOR), full.camera.size)
        marks.append(clock())
        localizer.process(image, t=k / full.fps, frame=k)
        marks.append(clock())
        cv2.imencode(".jpg", full.render(k), quality)
        marks.append(clock())
        for name, seconds in zip(names, np.diff(marks), strict=True):
            steps[name].append(float(seconds))
    return {name: statistics.median(values) for name, values in steps.items()}


def main() -> None:
    from groundgazer.tuning import tune_process

    tune_process()  # as the command line runs (one BLAS thread, buffers reused)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--cpu-frames", type=int, default=8)
    parser.add_argument("--keep", type=Path, default=None, help="data dir to use (must be empty)")
    args = parser.parse_args()
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        data_dir = args.keep or Path(tmp) / "fresh"
        result = run_demo(args.seconds, data_dir)
    load_after = os.getloadavg()
    arrivals = result["arrivals"]
    rate_s = first_camera_rate_s(arrivals)
    print(f"load average before {load_before[0]:.2f}, after {load_after[0]:.2f} (1 min)")
    print(f"{result['banner']}")
    print(f"banner after            {result['banner_s']:6.2f} s")
    print(f"/health up after        {result['health_s']:6.2f} s")
    print(f"first pose after        {arrivals[0] if arrivals else float('nan'):6.2f} s")
    print(
        f"first second with >= {RATE_POSES_PER_S} poses ends at "
        + (f"{rate_s:6.2f} s" if rate_s is not None else "never")
    )
    milestones = {
        "the banner": result["banner_s"],
        "/health": result["health_s"],
        "the first pose": arrivals[0] if arrivals else None,
    }
    for name, moment in milestones.items():
        sample = next((c for c in result["cpu_samples"] if moment and c[0] >= moment), None)
        if sample is not None:
            print(
                f"CPU used by {name}: demo process {sample[1]:.1f} s, render worker {sample[2]:.1f} s"
            )
    if rate_s is not None:
        at, server_cpu, worker_cpu = next(
            (sample for sample in result["cpu_samples"] if sample[0] >= rate_s),
            result["cpu_samples"][-1],
        )
        print(
            f"CPU used by then (at {at:.1f} s): demo process {server_cpu:.1f} s, "
            f"its render worker {worker_cpu:.1f} s"
        )
    at, server_cpu, worker_cpu = result["cpu_samples"][-1]
    print(
        f"CPU used in {at:.0f} s: demo process {server_cpu:.1f} s, render worker {worker_cpu:.1f} s"
    )
    window = args.seconds
    in_window = [a for a in arrivals if a <= window]
    print(
        f"poses over the first {window:.0f} s: {len(in_window)} ({len(in_window) / window:.2f}/s)"
    )
    bins = [sum(lo <= a < lo + 5 for a in arrivals) / 5 for lo in range(0, int(window), 5)]
    print("poses/s per 5 s:        " + " ".join(f"{b:5.2f}" for b in bins))
    acc = accuracy(result["stored"], 240)
    print(
        f"stored: {acc['frames']} frames, {acc['with_pose']} with a pose, {acc['anchored']} anchored"
    )
    if acc["mae"] is not None:
        print(
            "anchored vs truth: MAE x {:.3f} y {:.3f} mm theta {:.3f} deg; "
            "max x {:.3f} y {:.3f} mm theta {:.3f} deg".format(*acc["mae"], *acc["max"])
        )
    if args.cpu_frames:
        steps = cpu_per_frame(args.cpu_frames)
        print(f"CPU per frame (median of {args.cpu_frames}, load {os.getloadavg()[0]:.2f}):")
        for name, seconds in steps.items():
            print(f"  {name:32s} {seconds * 1000:6.1f} ms")


if __name__ == "__main__":
    main()
