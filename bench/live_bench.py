"""Live-path benchmark: simulated robots push JPEG frames at camera rate; per frame, the time
from the start of its push request to its pose message on a WebSocket client.

    .venv/bin/python bench/live_bench.py [--robots 1,2,4] [--fps 30]
        [--seconds 20] [--frames 150] [--json OUT.json] [--database-url URL]

1. Frames: the simulator's ``paper`` preset (seed ``--seed``), ``--frames`` full-size frames
   rendered once and re-encoded as JPEG (quality 90, what a camera sends), cached with their
   rig.yaml and floor.yaml under the temp dir (``gg-live-bench/``); a robot drives them forth
   and back (0, 1, ..., N-1, N-2, ..., 1, 0, ...) so the motion never jumps.
2. Server: ``groundgazer serve --no-viser`` in its own process on a free 127.0.0.1 port with
   its own data dir (SQLite there, or ``--database-url``), started once for the whole bench.
3. For each robot count: that many ``push`` runs; one process per robot with a WebSocket
   client on ``/ws/poses?run=ID`` and a pusher (``POST /api/push/ID/frames?t=``; up to 4
   requests in flight, so a slow response does not hold back the camera's schedule).  ``t``
   is the frame's time in the drive, k x 0.12 s for the k-th push (the drive's frames are
   1/8.33 s apart, so the motion between two pushes is what the drive took); with
   ``--frame-times push`` it is the time since the robot's start, which at 30 frames/s makes
   the robot 3.6 times faster than it drove, faster than the localizer's motion check allows
   (it restarts its motion history on every frame, and localizing costs more).  All robots start together and push for ``--seconds``.
   Latency = pose message received - push request started (one machine, one monotonic clock).
   Unanswered = frames pushed (202) whose pose never came (within ``--grace-s`` after the last
   push); server dropped = the run's ``dropped`` count; not sent = frames a robot skipped
   because its 4 requests were all still open (the server is not taking frames at that rate);
   push request = the request alone, to its 202 (the server's decode and queueing).  The first ``--warmup-s`` of every
   robot (the localizer's first search) is left out of the percentiles, not of the counts.
   The server's own view (``live.arrival_to_broadcast_p50/p99_ms``, last 300 frames) is
   read from ``GET /api/runs/ID/stats`` before each run is stopped.
With ``--profile DIR`` py-spy (``pip install py-spy``) samples the server process while the
robots push, one collapsed-stack file per step.  The server process's CPU and its
descendants' (the runs' localizer processes) are reported apart, per frame.
Prints a markdown table (one row per robot count and rate) with the load average before and
during and the cores; ``--json`` writes every number.  A bench that does not finish within
``--deadline-s`` stops its robots and the server and exits 1.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import suppress
from dataclasses import asdict, dataclass, field
from pathlib import Path

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

JPEG_QUALITY = 90
IN_FLIGHT = 4  # push requests a robot keeps open at once
DRIVE_PERIOD_S = 3.0 / 25.0  # the paper drive's frames are 1/8.33 s apart


class BenchError(Exception):
    """The bench cannot go on: a one-line reason for the user."""


# --- frames -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FrameSet:
    folder: Path
    jpegs: tuple[Path, ...]
    rig: Path
    floor: Path


def cached_frames(*, frames: int, seed: int, cache_root: Path | None = None) -> FrameSet:
    """The ``paper`` drive's first ``frames`` frames as JPEG files, rendered on first use."""
    root = cache_root or Path(tempfile.gettempdir()) / "gg-live-bench"
    folder = root / f"paper-seed{seed}-{frames}f-q{JPEG_QUALITY}"
    jpegs = tuple(folder / "frames" / f"{k:06d}.jpg" for k in range(frames))
    done = folder / "complete"
    if not done.exists():
        _render(folder, frames=frames, seed=seed)
        done.write_text("ok\n")
    return FrameSet(folder, jpegs, folder / "rig.yaml", folder / "floor.yaml")


def _render(folder: Path, *, frames: int, seed: int) -> None:
    import cv2

    from groundgazer.floor import save_floor
    from groundgazer.rig import save_rig
    from groundgazer.sim import Simulator, preset

    (folder / "frames").mkdir(parents=True, exist_ok=True)
    sim = Simulator(preset("paper"), seed=seed, frames=frames)
    save_rig(sim.rig, folder / "rig.yaml")
    save_floor(sim.floor, folder / "floor.yaml")
    started = time.monotonic()
    for k in range(frames):
        ok, data = cv2.imencode(".jpg", sim.render(k), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if not ok:
            raise BenchError(f"frame {k}: JPEG encoding failed")
        (folder / "frames" / f"{k:06d}.jpg").write_bytes(data.tobytes())
        if k % 10 == 9 or k == frames - 1:
            _say(f"rendered {k + 1}/{frames} frames ({time.monotonic() - started:.0f} s)")


def drive_order(count: int, pushes: int) -> list[int]:
    """Frame indices forth and back (0..N-1, N-2..1, 0..) for ``pushes`` pushes."""
    if count == 1:
        return [0] * pushes
    lap = list(range(count)) + list(range(count - 2, 0, -1))
    return [lap[k % len(lap)] for k in range(pushes)]


# --- the server ---------------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServerProcess:
    """``groundgazer serve`` in a child process; ``with`` waits for /health and stops it after."""

    def __init__(self, data_dir: Path, *, database_url: str | None, start_timeout_s: float = 60):
        self.data_dir = data_dir
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.database_url = database_url
        self.start_timeout_s = start_timeout_s
        self.log_path = data_dir / "server.log"
        self._process: subprocess.Popen | None = None

    def __enter__(self) -> ServerProcess:
        env = {**os.environ, "GG_VISER_ENABLED": "false"}
        env.pop("GG_API_TOKEN", None)
        if self.database_url:
            env["GG_DATABASE_URL"] = self.database_url
        command = [sys.executable, "-m", "groundgazer", "serve", "--no-viser"]
        command += ["--port", str(self.port), "--data-dir", str(self.data_dir)]
        log = self.log_path.open("wb")
        self._process = subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + self.start_timeout_s
        while time.monotonic() < deadline:
            if self._process.poll() is not None:
                raise BenchError(f"the server exited at its start: {self.log_tail()}")
            with suppress(httpx.HTTPError):
                if httpx.get(self.url + "/health", timeout=2).status_code == 200:
                    return self
            time.sleep(0.2)
        self.__exit__(None, None, None)
        raise BenchError(f"the server did not answer /health in {self.start_timeout_s:g} s")

    def __exit__(self, *_exc) -> None:
        process, self._process = self._process, None
        if process is None or process.poll() is not None:
            return
        process.send_signal(signal.SIGINT)  # uvicorn's clean shutdown: runs stopped, poses flushed
        try:
            process.wait(20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(5)

    @property
    def pid(self) -> int | None:
        return self._process.pid if self._process is not None else None

    def cpu_s(self) -> ProcessCpu | None:
        """CPU seconds (user + system) of the server process and of its descendants (the fork
        server and the runs' localizer processes); None where /proc is not there."""
        if self._process is None:
            return None
        return process_tree_cpu_s(self._process.pid)

    def log_tail(self, lines: int = 5) -> str:
        text = self.log_path.read_text(errors="replace") if self.log_path.exists() else ""
        return " | ".join(text.strip().splitlines()[-lines:]) or "(no output)"


def _stat_fields(pid: str) -> list[str] | None:
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text[text.rindex(")") + 2 :].split()  # the fields after "pid (comm)"


@dataclass(frozen=True)
class ProcessCpu:
    """CPU seconds (user + system) of one process and, separately, of its living descendants."""

    server_s: float
    descendants_s: float

    def __sub__(self, other: ProcessCpu) -> ProcessCpu:
        return ProcessCpu(self.server_s - other.server_s, self.descendants_s - other.descendants_s)


def process_tree_cpu_s(pid: int) -> ProcessCpu | None:
    """utime + stime of ``pid``, and of all its living descendants (Linux /proc), in seconds.
    A localizer process is a grandchild (the fork server's child), so all descendants count;
    take the second sample before the runs stop, while their processes still live."""
    ticks = os.sysconf("SC_CLK_TCK")
    own = _stat_fields(str(pid))
    if own is None:
        return None
    parents: dict[str, str] = {}
    cpu: dict[str, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and entry.name != str(pid):
            fields = _stat_fields(entry.name)
            if fields is not None:
                parents[entry.name] = fields[1]  # ppid
                cpu[entry.name] = int(fields[11]) + int(fields[12])  # utime, stime (proc(5))
    tree, frontier = set(), {str(pid)}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - tree
        tree |= frontier
    descendants = sum(cpu[child] for child in tree)
    return ProcessCpu((int(own[11]) + int(own[12])) / ticks, descendants / ticks)


def api(client: httpx.Client, method: str, path: str, **kwargs) -> dict:
    response = client.request(method, path, **kwargs)
    if response.status_code >= 400:
        raise BenchError(f"{method} {path}: {response.status_code} {response.text[:200]}")
    return response.json()


# --- one robot (its own process) ----------------------------------------------------------------


@dataclass
class RobotResult:
    run_id: int
    pushed: int = 0  # frames the server took (202)
    refused: int = 0  # push requests that failed (non-202 or a transport error)
    skipped: int = 0  # frames not sent: IN_FLIGHT requests were still open (a robot's backlog)
    late_ms_max: float = 0.0  # how far the pusher fell behind its schedule
    latencies_ms: list[float] = field(default_factory=list)  # after the warm-up
    request_ms: list[float] = field(default_factory=list)  # push request to its 202, likewise
    unanswered: int = 0
    unanswered_warmup: int = 0
    error: str | None = None


def robot(
    url: str,
    run_id: int,
    jpegs: list[str],
    *,
    fps: float,
    seconds: float,
    start_at: float,
    warmup_s: float,
    grace_s: float,
    frame_period_s: float | None,
    results: mp.Queue,
) -> None:
    """Push ``jpegs`` (in drive order) at ``fps`` from ``start_at`` (monotonic) for ``seconds``,
    receive the run's poses on a WebSocket; put a ``RobotResult`` (as a dict) on ``results``."""
    result = RobotResult(run_id)
    try:
        _robot(
            url, run_id, jpegs, fps, seconds, start_at, warmup_s, grace_s, frame_period_s, result
        )
    except Exception as exc:
        result.error = f"{type(exc).__name__}: {exc}"
    results.put(asdict(result))


def _robot(
    url, run_id, jpegs, fps, seconds, start_at, warmup_s, grace_s, frame_period_s, result
) -> None:
    from websockets.sync.client import connect

    frames = [Path(p).read_bytes() for p in sorted(set(jpegs))]
    by_path = dict(zip(sorted(set(jpegs)), frames, strict=True))
    pose_at: dict[int, float] = {}  # frame index -> monotonic time its pose arrived
    ws_url = url.replace("http://", "ws://") + f"/ws/poses?run={run_id}"
    with connect(ws_url, max_size=None, open_timeout=20) as ws:
        receiving = threading.Event()
        receiving.set()

        def receive() -> None:
            while receiving.is_set():
                try:
                    raw = ws.recv(timeout=0.2)
                except TimeoutError:
                    continue
                except Exception:  # closed
                    return
                now = time.monotonic()
                message = json.loads(raw)
                if message.get("type") == "pose" and message.get("run_id") == run_id:
                    pose_at.setdefault(int(message["frame"]), now)

        receiver = threading.Thread(target=receive, daemon=True)
        receiver.start()
        sent_at: dict[int, float] = {}  # frame index -> push request start
        lock = threading.Lock()
        pushes = int(round(seconds * fps))
        order = drive_order(len(jpegs), pushes)
        slots = threading.BoundedSemaphore(IN_FLIGHT)
        with httpx.Client(base_url=url, timeout=10) as client:

            def push(path: str, t: float) -> None:
                started = time.monotonic()
                try:
                    response = client.post(
                        f"/api/push/{run_id}/frames",
                        content=by_path[path],
                        params={"t": f"{t:.6f}"},
                        headers={"content-type": "image/jpeg"},
                    )
                except httpx.HTTPError:
                    with lock:
                        result.refused += 1
                    return
                finally:
                    slots.release()
                answered = time.monotonic()
                with lock:
                    if response.status_code == 202:
                        result.pushed += 1
                        sent_at[int(response.json()["frame"])] = started
                        if started - start_at >= warmup_s:
                            result.request_ms.append((answered - started) * 1000)
                    else:
                        result.refused += 1

            time.sleep(max(0.0, start_at - time.monotonic()))
            with ThreadPoolExecutor(IN_FLIGHT) as pool:
                for k in range(pushes):
                    due = start_at + k / fps
                    time.sleep(max(0.0, due - time.monotonic()))
                    result.late_ms_max = max(result.late_ms_max, (time.monotonic() - due) * 1000)
                    if not slots.acquire(blocking=False):  # the server is that far behind
                        result.skipped += 1
                        continue
                    # the frame's time: the drive's own (frames k/8.33 s apart, what the
                    # motion between them took), or with --frame-times push when it was pushed
                    t = k * frame_period_s if frame_period_s else time.monotonic() - start_at
                    pool.submit(push, jpegs[order[k]], t)
        last_push = time.monotonic()
        # the poses of the last frames: wait until all have come or the grace time is over
        while time.monotonic() - last_push < grace_s and not sent_at.keys() <= pose_at.keys():
            time.sleep(0.05)
        receiving.clear()
        receiver.join(2)
    for index, started in sent_at.items():
        warm = started - start_at < warmup_s
        if index not in pose_at:
            result.unanswered += 1
            result.unanswered_warmup += warm
        elif not warm:
            result.latencies_ms.append((pose_at[index] - started) * 1000)


# --- one step: N robots at a rate ---------------------------------------------------------------


@dataclass
class StepResult:
    robots: int
    fps: float
    seconds: float
    cores: int
    load_before: tuple[float, float, float]
    load_during: tuple[float, float, float]
    pushed: int
    refused: int
    skipped: int
    unanswered: int
    unanswered_warmup: int
    server_dropped: int
    p50_ms: float | None
    p95_ms: float | None
    p99_ms: float | None
    max_ms: float | None
    request_p50_ms: float | None  # the push request alone (to its 202)
    request_p99_ms: float | None
    localized: int  # frames the runs localized (the server's ``frames``)
    server_cpu_s: float | None  # the server process's CPU (all its threads) over the step
    localizer_cpu_s: float | None  # its descendants' (the runs' localizer processes) likewise
    server_p50_ms: list[float | None]  # per run, the server's arrival -> broadcast
    server_p99_ms: list[float | None]
    late_ms_max: float
    errors: list[str]


def run_step(
    server: ServerProcess, frames: FrameSet, *, robots: int, fps: float, args: argparse.Namespace
) -> StepResult:
    _say(f"{robots} robot(s) at {fps:g} frames/s for {args.seconds:g} s")
    context = mp.get_context("spawn")
    results: mp.Queue = context.Queue()
    with httpx.Client(base_url=server.url, timeout=30) as client:
        run_ids = []
        for k in range(robots):
            run = api(
                client,
                "POST",
                "/api/runs",
                json={
                    "source": "push",
                    "rig": str(frames.rig),
                    "floor": str(frames.floor),
                    "name": f"live bench: {robots} robot(s) at {fps:g}/s, robot {k + 1}",
                },
            )
            run_ids.append(run["id"])
        start_at = time.monotonic() + 3.0 + robots  # the robots' processes and sockets are up
        processes = [
            context.Process(
                target=robot,
                args=(server.url, run_id, [str(p) for p in frames.jpegs]),
                kwargs={
                    "fps": fps,
                    "seconds": args.seconds,
                    "start_at": start_at,
                    "warmup_s": args.warmup_s,
                    "grace_s": args.grace_s,
                    "frame_period_s": DRIVE_PERIOD_S if args.frame_times == "drive" else None,
                    "results": results,
                },
                daemon=True,
            )
            for run_id in run_ids
        ]
        load_before = os.getloadavg()
        cpu_before = server.cpu_s()
        for process in processes:
            process.start()
        profiler = _profile(server, args, robots=robots, fps=fps, start_at=start_at)
        deadline = start_at + args.seconds + args.grace_s + 60
        collected: list[dict] = []
        load_during = load_before
        try:
            while len(collected) < robots:
                if time.monotonic() > deadline:
                    raise BenchError(f"{robots} robot(s): no result from every robot in time")
                if time.monotonic() < start_at + args.seconds:
                    load_during = os.getloadavg()  # the 1-min load while the robots push
                with suppress(Exception):
                    collected.append(results.get(timeout=0.5))
                if len(collected) < robots and not any(p.is_alive() for p in processes):
                    with suppress(Exception):
                        collected.append(results.get(timeout=1.0))
                    if len(collected) < robots:
                        raise BenchError(
                            f"{robots} robot(s): a robot process died without a result"
                        )
            stats = [client.get(f"/api/runs/{run_id}/stats").json() for run_id in run_ids]
            cpu_after = server.cpu_s()  # before the stop ends the runs' localizer processes
        finally:
            if profiler is not None:
                profiler.wait(args.seconds + 30)
            for process in processes:
                process.join(5)
                if process.is_alive():
                    process.terminate()
            for run_id in run_ids:
                with suppress(httpx.HTTPError):
                    client.post(f"/api/runs/{run_id}/stop")
        runs = [api(client, "GET", f"/api/runs/{run_id}") for run_id in run_ids]
    dropped = [run["dropped"] for run in runs]
    localized = sum(run["frames"] for run in runs)
    cpu = cpu_after - cpu_before if cpu_before is not None and cpu_after is not None else None
    latencies = np.array([ms for r in collected for ms in r["latencies_ms"]], dtype=np.float64)
    requests = np.array([ms for r in collected for ms in r["request_ms"]], dtype=np.float64)

    def pct(q: float, values: np.ndarray = latencies) -> float | None:
        return float(np.percentile(values, q)) if values.size else None

    return StepResult(
        robots=robots,
        fps=fps,
        seconds=args.seconds,
        cores=os.cpu_count() or 0,
        load_before=load_before,
        load_during=load_during,
        pushed=sum(r["pushed"] for r in collected),
        refused=sum(r["refused"] for r in collected),
        skipped=sum(r["skipped"] for r in collected),
        unanswered=sum(r["unanswered"] for r in collected),
        unanswered_warmup=sum(r["unanswered_warmup"] for r in collected),
        server_dropped=sum(dropped),
        localized=localized,
        server_cpu_s=cpu.server_s if cpu is not None else None,
        localizer_cpu_s=cpu.descendants_s if cpu is not None else None,
        p50_ms=pct(50),
        p95_ms=pct(95),
        p99_ms=pct(99),
        max_ms=float(latencies.max()) if latencies.size else None,
        request_p50_ms=pct(50, requests),
        request_p99_ms=pct(99, requests),
        server_p50_ms=[s.get("arrival_to_broadcast_p50_ms") for s in stats],
        server_p99_ms=[s.get("arrival_to_broadcast_p99_ms") for s in stats],
        late_ms_max=max(r["late_ms_max"] for r in collected),
        errors=[r["error"] for r in collected if r["error"]],
    )


# --- output -------------------------------------------------------------------------------------


def _ms(value: float | None) -> str:
    return "—" if value is None else f"{value:.0f}"


def _cpu_per(cpu_s: float | None, frames: int) -> str:
    return _ms(cpu_s * 1000 / frames if cpu_s is not None and frames else None)


def _profile(
    server: ServerProcess, args: argparse.Namespace, *, robots: int, fps: float, start_at: float
) -> subprocess.Popen | None:
    """With ``--profile DIR``: py-spy samples the server process while the robots push (after
    their warm-up), into ``DIR/server-<robots>x<fps>.txt`` (collapsed stacks, one per line)."""
    if args.profile is None or server.pid is None:
        return None
    args.profile.mkdir(parents=True, exist_ok=True)
    out = args.profile / f"server-{robots}x{fps:g}.txt"
    delay = max(0.0, start_at + args.warmup_s - time.monotonic())
    duration = max(1, int(args.seconds - args.warmup_s))
    py_spy = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
    if not Path(py_spy).is_file():
        raise BenchError("--profile needs py-spy: pip install py-spy")
    command = [py_spy, "record", "-p", str(server.pid), "-r", "200", "-d", str(duration)]
    command += ["-f", "raw", "-o", str(out), "--nonblocking"]
    script = f"sleep {delay:.2f}; exec {' '.join(command)}"
    return subprocess.Popen(["sh", "-c", script], stdout=subprocess.DEVNULL)


def _per_run(values: list[float | None]) -> str:
    return ", ".join(_ms(v) for v in values)


def markdown_table(steps: list[StepResult]) -> str:
    lines = [
        "| robots x frames/s | pushed (not sent) | push→pose p50 / p95 / p99 / max (ms) | unanswered (warm-up) "
        "| server dropped | push request p50 / p99 (ms) "
        "| server arrival→broadcast p50 / p99 per run (ms) | server process CPU per pushed frame (ms) "
        "| localizer processes CPU per localized frame (ms) "
        "| load before → during | cores |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in steps:
        latency = " / ".join(_ms(v) for v in (s.p50_ms, s.p95_ms, s.p99_ms, s.max_ms))
        server = " / ".join((_per_run(s.server_p50_ms), _per_run(s.server_p99_ms)))
        lines.append(
            f"| {s.robots} x {s.fps:g} | {s.pushed} ({s.skipped}) | {latency} "
            f"| {s.unanswered} ({s.unanswered_warmup}) | {s.server_dropped} "
            f"| {_ms(s.request_p50_ms)} / {_ms(s.request_p99_ms)} | {server} "
            f"| {_cpu_per(s.server_cpu_s, s.pushed)} | {_cpu_per(s.localizer_cpu_s, s.localized)} "
            f"| {s.load_before[0]:.2f} → {s.load_during[0]:.2f} | {s.cores} |"
        )
    return "\n".join(lines)


def _say(message: str) -> None:
    print(f"live bench: {message}", file=sys.stderr, flush=True)


def parse_steps(robots: str, rates: str) -> list[tuple[int, float]]:
    """``--robots 1,2,4 --fps 30`` -> [(1, 30), (2, 30), (4, 30)]; ``--fps 30,8.33`` runs each
    robot count at each rate."""
    try:
        counts = [int(x) for x in robots.split(",") if x.strip()]
        fps = [float(x) for x in rates.split(",") if x.strip()]
    except ValueError:
        raise BenchError(
            f"--robots / --fps: expected comma-separated numbers, got {robots!r} / {rates!r}"
        ) from None
    if not counts or not fps or min(counts) < 1 or min(fps) <= 0:
        raise BenchError(f"--robots / --fps: expected positive numbers, got {robots!r} / {rates!r}")
    return [(n, rate) for rate in fps for n in counts]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", default="1,2,4", help="robot counts, comma-separated")
    parser.add_argument("--fps", default="30", help="frames/s per robot, comma-separated")
    parser.add_argument("--seconds", type=float, default=20.0, help="push time per step")
    parser.add_argument("--frames", type=int, default=150, help="frames of the drive to render")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--warmup-s", type=float, default=1.0, help="left out of the percentiles")
    parser.add_argument("--grace-s", type=float, default=5.0, help="wait for the last poses")
    parser.add_argument("--deadline-s", type=float, default=1800.0, help="the whole bench")
    parser.add_argument("--database-url", default=None, help="e.g. postgresql+psycopg://...")
    parser.add_argument("--cache-dir", type=Path, default=None, help="rendered frames (temp dir)")
    parser.add_argument("--json", type=Path, default=None, help="write every number here")
    parser.add_argument(
        "--frame-times",
        choices=("drive", "push"),
        default="drive",
        help="?t= of a frame: the drive's time of it (default) or when it was pushed",
    )
    parser.add_argument(
        "--profile", type=Path, default=None, help="py-spy the server into this folder"
    )
    args = parser.parse_args(argv)
    try:
        steps = parse_steps(args.robots, args.fps)
        if args.seconds <= 0 or args.frames < 1:
            raise BenchError("--seconds and --frames must be positive")
        return _bench(steps, args)
    except BenchError as exc:
        print(f"live bench: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("live bench: interrupted", file=sys.stderr)
        return 130


def _bench(steps: list[tuple[int, float]], args: argparse.Namespace) -> int:
    timer = threading.Timer(args.deadline_s, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.daemon = True
    timer.start()  # past the deadline: KeyboardInterrupt, and the with-blocks clean up
    results: list[StepResult] = []
    try:
        frames = cached_frames(frames=args.frames, seed=args.seed, cache_root=args.cache_dir)
        with (
            tempfile.TemporaryDirectory(prefix="gg-live-bench-") as tmp,
            ServerProcess(Path(tmp), database_url=args.database_url) as server,
        ):
            for robots, fps in steps:
                results.append(run_step(server, frames, robots=robots, fps=fps, args=args))
                for error in results[-1].errors:
                    _say(f"a robot failed: {error}")
    finally:
        timer.cancel()
        if results:  # what was measured, also when a later step failed
            print(markdown_table(results))
            if args.json is not None:
                args.json.write_text(json.dumps([asdict(s) for s in results], indent=2) + "\n")
    return 1 if any(s.errors for s in results) else 0


if __name__ == "__main__":
    sys.exit(main())
