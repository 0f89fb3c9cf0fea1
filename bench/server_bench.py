"""Server benchmark: pose storage rate, WebSocket fan-out latency, history queries over 1M poses,
on SQLite and PostgreSQL side by side in one run.

    OMP_NUM_THREADS=1 .venv/bin/python bench/server_bench.py [--poses 1000000] [--clients 50] [--rate 30] [--seconds 10]
        [--databases sqlite,postgresql]

Databases: SQLite is the data dir's file (WAL, synchronous=NORMAL); PostgreSQL is a throwaway
server of Debian's package on this machine (tests/postgres.py) with its default durability
(fsync on, synchronous_commit on), reached over a unix socket, VACUUM ANALYZE after the load
(what autovacuum does on a lab server).  Steps 1, 3 and 4 run once per database; the fan-out
(2.) involves no database and runs once.

1. Poses stored per second: the recorder's batched inserts (what a run does), and
   ``crud.insert_poses`` in 10k batches (how the million poses of 3. are loaded).
2. Fan-out: uvicorn in-process on 127.0.0.1, ``--clients`` WebSocket clients
   (``websockets`` asyncio client) on ``/ws/poses?run=ID``, poses published from a
   worker thread at ``--rate`` Hz for ``--seconds``; latency = receive time - publish
   time (same clock); lost = published - received per client.
3. History: ``--poses`` poses in one run (beside a second run), then time windows of
   60 s (limit 1000, with the total count) through ``crud.query_pose_dicts`` and over HTTP.
4. Pose history as a whole: a run of ``--export-poses`` poses (every 50th frame without a
   pose), ``GET /api/runs/{id}/poses?limit=20000`` (JSON) and the streamed ``poses.csv`` /
   ``poses.tum`` exports, in the server process (query + text, no HTTP) and over HTTP
   (the whole body read; median of ``--repeats``), and the ROS 2 bag (``poses.mcap``, one
   request).  The HTTP client runs in the server's process and shares its GIL: an outside
   client (curl) sees 10-30 ms less for the JSON page.
Prints one table (a column per database); the lead copies it into docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import statistics
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np
from sqlmodel import Session

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import sqlalchemy as sa  # noqa: E402

from groundgazer.poses import Pose, PoseStatus  # noqa: E402
from server import crud  # noqa: E402
from server.crud import PoseQuery  # noqa: E402
from server.db import create_db_engine, init_db  # noqa: E402
from server.messages import PoseMessage  # noqa: E402
from server.recorder import Recorder  # noqa: E402
from server.testing import ServerThread, fake_app  # noqa: E402
from tests.postgres import ThrowawayPostgres  # noqa: E402

RATE_HZ_DEFAULT = 30.0


@dataclass(frozen=True)
class TimedPoseMessage(PoseMessage):
    """A pose message with its publish time (``time.perf_counter()``) for the fan-out latency."""

    sent: float = 0.0

    def to_dict(self) -> dict:
        return {**super().to_dict(), "sent": self.sent}


def synthetic_poses(count: int, *, rate_hz: float = RATE_HZ_DEFAULT, start: int = 0) -> list[Pose]:
    return [
        Pose(
            k,
            k / rate_hz,
            1.0 + 1e-4 * k,
            2.0,
            float((k * 0.1) % 360 - 180),
            PoseStatus.TRACKED,
            True,
            (6, 12),
        )
        for k in range(start, start + count)
    ]


def poses_with_gaps(count: int, *, rate_hz: float = RATE_HZ_DEFAULT) -> list[Pose]:
    """``synthetic_poses`` with every 50th frame lost (no pose: NULL x, y, theta, square)."""
    return [
        Pose(p.frame, p.t, None, None, None, PoseStatus.LOST, False) if p.frame % 50 == 7 else p
        for p in synthetic_poses(count, rate_hz=rate_hz)
    ]


def bench_storage(url: str, *, count: int) -> dict[str, float]:
    engine = create_db_engine(url)
    init_db(engine)
    with Session(engine) as session:
        run_id = crud.create_run(session, source="bench").id
    poses = synthetic_poses(count)
    recorder = Recorder(engine, flush_interval_s=0.5)
    recorder.start()
    started = time.perf_counter()
    for pose in poses:
        recorder.add_pose(run_id, pose)
    recorder.stop()  # the last flush
    recorder_rate = count / (time.perf_counter() - started)
    engine.dispose()
    return {"recorder_poses_per_s": recorder_rate}


def load_million(url: str, *, count: int) -> tuple[int, float]:
    engine = create_db_engine(url)
    init_db(engine)
    with Session(engine) as session:
        other = crud.create_run(session, source="other", status="stopped").id
        crud.insert_poses(session, run_id=other, poses=synthetic_poses(50_000))
        run_id = crud.create_run(session, source="bench", status="stopped").id
    started = time.perf_counter()
    batch = 10_000
    with Session(engine) as session:
        for first in range(0, count, batch):
            crud.insert_poses(
                session,
                run_id=run_id,
                poses=synthetic_poses(min(batch, count - first), start=first),
            )
    rate = count / (time.perf_counter() - started)
    engine.dispose()
    return run_id, rate


def settle(url: str) -> None:
    """PostgreSQL: VACUUM ANALYZE after the bulk load (what autovacuum does on a lab server: the
    visibility map lets the count use the index alone).  Nothing to do on SQLite."""
    engine = create_db_engine(url)
    if engine.dialect.name == "postgresql":
        with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as connection:
            connection.execute(sa.text("VACUUM ANALYZE"))
    engine.dispose()


def bench_history(
    db_url: str, run_id: int, *, count: int, url: str | None, windows: int = 30
) -> dict[str, float]:
    engine = create_db_engine(db_url)
    span_s = count / RATE_HZ_DEFAULT
    rng = random.Random(0)
    starts = [rng.uniform(0, span_s - 60) for _ in range(windows)]
    crud_ms = []
    with Session(engine) as session:
        crud.query_pose_dicts(session, PoseQuery(run_id, 0, 60, limit=1000))  # warm the cache
        for start in starts:
            t0 = time.perf_counter()
            rows, total = crud.query_pose_dicts(
                session, PoseQuery(run_id, start, start + 60, limit=1000)
            )
            crud_ms.append((time.perf_counter() - t0) * 1000)
            assert len(rows) == 1000 and total >= 1799, (len(rows), total)
        t0 = time.perf_counter()
        _, total = crud.query_pose_dicts(session, PoseQuery(run_id, limit=1000))
        whole_ms = (time.perf_counter() - t0) * 1000
        assert total == count
    engine.dispose()
    result = {
        "query_crud_p50_ms": statistics.median(crud_ms),
        "query_crud_max_ms": max(crud_ms),
        "query_whole_run_ms": whole_ms,
    }
    if url is not None:
        http_ms = []
        with httpx.Client(base_url=url) as client:
            client.get(f"/api/runs/{run_id}/poses", params={"start": 0, "end": 60})
            for start in starts:
                t0 = time.perf_counter()
                response = client.get(
                    f"/api/runs/{run_id}/poses", params={"start": start, "end": start + 60}
                )
                http_ms.append((time.perf_counter() - t0) * 1000)
                assert response.status_code == 200 and len(response.json()["data"]) == 1000
        result |= {
            "query_http_p50_ms": statistics.median(http_ms),
            "query_http_max_ms": max(http_ms),
        }
    return result


def load_export_run(db_url: str, *, count: int) -> int:
    engine = create_db_engine(db_url)
    init_db(engine)
    poses = poses_with_gaps(count)
    with Session(engine) as session:
        run_id = crud.create_run(session, source="export", status="stopped").id
        assert run_id is not None
        for first in range(0, count, 10_000):
            crud.insert_poses(session, run_id=run_id, poses=poses[first : first + 10_000])
    engine.dispose()
    return run_id


def _median_ms(call, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        call()
        times.append((time.perf_counter() - t0) * 1000)
    return statistics.median(times)


def bench_exports(
    db_url: str, run_id: int, *, count: int, json_rows: int, url: str, repeats: int
) -> dict[str, float]:
    """Whole-history reads of one run: in the server process (what the route handlers compute)
    and over HTTP."""
    from server.pose_text import CSV_HEADER, TUM_HEADER, csv_lines, poses_json, tum_text
    from server.routes.poses import export_chunks

    engine = create_db_engine(db_url)

    def json_in_process() -> None:
        with Session(engine) as session:
            rows, total = crud.query_pose_rows(session, PoseQuery(run_id, limit=json_rows))
            assert len(rows) == json_rows and total == count
            poses_json(rows, total)

    def export_in_process(header: str, render) -> None:
        for _ in export_chunks(engine, PoseQuery(run_id), header=header, render=render):
            pass

    result = {
        "json_process_ms": _median_ms(json_in_process, repeats),
        "csv_process_ms": _median_ms(lambda: export_in_process(CSV_HEADER, csv_lines), repeats),
        "tum_process_ms": _median_ms(lambda: export_in_process(TUM_HEADER, tum_text), repeats),
    }
    engine.dispose()
    with httpx.Client(base_url=url, timeout=120) as client:

        def get(path: str, **params) -> httpx.Response:
            response = client.get(f"/api/runs/{run_id}/{path}", params=params)
            assert response.status_code == 200, response.text
            return response

        page = get("poses", limit=json_rows).json()
        assert len(page["data"]) == json_rows and page["count"] == count
        assert get("poses.csv").text.count("\n") == count + 1
        result |= {
            "json_http_ms": _median_ms(lambda: get("poses", limit=json_rows), repeats),
            "csv_http_ms": _median_ms(lambda: get("poses.csv"), repeats),
            "tum_http_ms": _median_ms(lambda: get("poses.tum"), repeats),
            "mcap_http_ms": _median_ms(lambda: get("poses.mcap"), 1),
        }
    return result


async def _clients(
    port: int, run_id: int, *, clients: int, expected: int, ready: threading.Event, timeout_s: float
):
    from websockets.asyncio.client import connect

    latencies: list[list[float]] = [[] for _ in range(clients)]

    async def one(index: int, sockets_open: list) -> None:
        async with connect(f"ws://127.0.0.1:{port}/ws/poses?run={run_id}", max_queue=None) as ws:
            sockets_open.append(ws)
            if len(sockets_open) == clients:
                ready.set()
            deadline = time.monotonic() + timeout_s
            while len(latencies[index]) < expected and time.monotonic() < deadline:
                try:
                    raw = await asyncio.wait_for(
                        ws.recv(), timeout=max(0.1, deadline - time.monotonic())
                    )
                except TimeoutError:
                    break
                message = json.loads(raw)
                if message["type"] == "pose":
                    latencies[index].append(time.perf_counter() - message["sent"])

    sockets_open: list = []
    await asyncio.gather(*(one(i, sockets_open) for i in range(clients)))
    return latencies


def bench_fanout(
    app, server: ServerThread, run_id: int, *, clients: int, rate_hz: float, seconds: float
) -> dict[str, float]:
    expected = int(rate_hz * seconds)
    ready = threading.Event()
    result: dict = {}

    def run_clients() -> None:
        result["latencies"] = asyncio.run(
            _clients(
                server.port,
                run_id,
                clients=clients,
                expected=expected,
                ready=ready,
                timeout_s=seconds + 30,
            )
        )

    thread = threading.Thread(target=run_clients)
    thread.start()
    if not ready.wait(60):
        raise RuntimeError("clients did not connect")
    time.sleep(0.5)  # the last subscriptions settle
    hub = app.state.hub
    period = 1.0 / rate_hz
    t_next = time.perf_counter()
    for k in range(expected):
        t_next += period
        time.sleep(max(0.0, t_next - time.perf_counter()))
        hub.publish(TimedPoseMessage(run_id, synthetic_poses(1, start=k)[0], time.perf_counter()))
    thread.join()
    latencies = result["latencies"]
    received = [len(x) for x in latencies]
    all_ms = np.concatenate([np.array(x) for x in latencies]) * 1000
    return {
        "fanout_clients": clients,
        "fanout_published": expected,
        "fanout_lost_total": int(sum(expected - r for r in received)),
        "fanout_p50_ms": float(np.percentile(all_ms, 50)),
        "fanout_p99_ms": float(np.percentile(all_ms, 99)),
        "fanout_max_ms": float(all_ms.max()),
    }


def bench_database(
    name: str, db_url: str, data_dir: Path, args: argparse.Namespace, server: ServerThread | None
) -> dict[str, float]:
    """Steps 1, 3, 4 on one database; ``data_dir`` holds the app's files (and SQLite's file)."""
    started = time.perf_counter()

    def stage(what: str) -> None:
        print(
            f"{name}: {what} ({time.perf_counter() - started:.0f} s)", file=sys.stderr, flush=True
        )

    stage("storage")
    storage = bench_storage(db_url, count=args.store)
    stage(f"loading {args.poses:,} poses")
    run_id, load_rate = load_million(db_url, count=args.poses)
    export_run = load_export_run(db_url, count=args.export_poses)
    settle(db_url)
    app = fake_app(data_dir, database_url=db_url, ws_queue_size=256)
    with ServerThread(app) as url:
        stage("history and exports")
        history = bench_history(db_url, run_id, count=args.poses, url=url)
        exports = bench_exports(
            db_url,
            export_run,
            count=args.export_poses,
            json_rows=min(args.json_poses, args.export_poses),
            url=url,
            repeats=args.repeats,
        )
    stage("done")
    return storage | {"load_poses_per_s": load_rate, "run_id": run_id} | history | exports


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=1_000_000, help="poses in the history run")
    parser.add_argument(
        "--store", type=int, default=200_000, help="poses for the recorder's storage rate"
    )
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--rate", type=float, default=30.0, help="published poses per second")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument(
        "--export-poses", type=int, default=100_000, help="poses in the export run (CSV / TUM)"
    )
    parser.add_argument(
        "--json-poses", type=int, default=20_000, help="poses in one JSON page of that run"
    )
    parser.add_argument("--repeats", type=int, default=5, help="repeats of each export timing")
    parser.add_argument(
        "--databases", default="sqlite,postgresql", help="comma-separated: sqlite, postgresql"
    )
    args = parser.parse_args()
    databases = [name.strip() for name in args.databases.split(",") if name.strip()]

    results: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="gg-bench-") as tmp:
        for name in databases:
            data_dir = Path(tmp) / name
            data_dir.mkdir()
            if name == "sqlite":
                results[name] = bench_database(
                    name, f"sqlite:///{data_dir / 'groundgazer.db'}", data_dir, args, None
                )
            elif name == "postgresql":
                with ThrowawayPostgres(fast=False) as postgres:
                    results[name] = bench_database(
                        name, postgres.create_database("bench"), data_dir, args, None
                    )
            else:
                parser.error(f"--databases: unknown {name!r} (expected sqlite, postgresql)")
        print("fan-out", file=sys.stderr, flush=True)
        fan_dir = Path(tmp) / "fanout"
        engine = create_db_engine(fan_dir / "groundgazer.db")
        init_db(engine)
        with Session(engine) as session:
            fan_run = crud.create_run(session, source="fan-out", status="stopped").id
        engine.dispose()
        app = fake_app(fan_dir, ws_queue_size=256)
        server = ServerThread(app)
        with server:
            fan = bench_fanout(
                app, server, fan_run, clients=args.clients, rate_hz=args.rate, seconds=args.seconds
            )

    json_rows = min(args.json_poses, args.export_poses)
    measures = [
        (f"recorder: poses stored per second ({args.store:,} poses)", "recorder_poses_per_s", "{:,.0f}"),
        (f"crud.insert_poses: poses per second ({args.poses:,} in 10k batches)", "load_poses_per_s", "{:,.0f}"),
        (f"history: 60 s window of {args.poses:,} poses, crud p50 / max (ms)", ("query_crud_p50_ms", "query_crud_max_ms"), "{:.1f}"),
        ("history: same over HTTP p50 / max (ms)", ("query_http_p50_ms", "query_http_max_ms"), "{:.1f}"),
        ("history: first page of the whole run + count (ms)", "query_whole_run_ms", "{:.1f}"),
        (f"JSON page of {json_rows:,} poses: in process / over HTTP (ms)", ("json_process_ms", "json_http_ms"), "{:.0f}"),
        (f"CSV export of {args.export_poses:,} poses: in process / over HTTP (ms)", ("csv_process_ms", "csv_http_ms"), "{:.0f}"),
        (f"TUM export of {args.export_poses:,} poses: in process / over HTTP (ms)", ("tum_process_ms", "tum_http_ms"), "{:.0f}"),
        (f"ROS 2 bag (poses.mcap) of {args.export_poses:,} poses over HTTP (ms)", "mcap_http_ms", "{:.0f}"),
    ]  # fmt: skip
    rows = []
    for label, keys, fmt in measures:
        keys = (keys,) if isinstance(keys, str) else keys
        rows.append(
            (label, [" / ".join(fmt.format(results[db][key]) for key in keys) for db in databases])
        )
    rows += [
        (
            f"fan-out: {fan['fanout_clients']} WS clients x {fan['fanout_published']} poses at {args.rate:g}/s: lost",
            [f"{fan['fanout_lost_total']}"],
        ),
        (
            "fan-out latency p50 / p99 / max (ms)",
            [
                f"{fan['fanout_p50_ms']:.2f} / {fan['fanout_p99_ms']:.2f} / {fan['fanout_max_ms']:.2f}"
            ],
        ),
    ]
    print(f"| measure | {' | '.join(databases)} |")
    print(f"|---|{'---|' * len(databases)}")
    for label, values in rows:
        print(f"| {label} | {' | '.join(values)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
