"""``groundgazer export RUN --format mcap|tum|csv [-o FILE] [--data-dir D]``: a stored run's poses.

Reads the server's database (``GG_DATABASE_URL``, else the SQLite file of ``--data-dir`` /
``GG_DATA_DIR``; brought to the newest schema as the server does at start) and writes what the
server's exports serve, byte for byte for CSV and TUM:

- ``csv``, ``tum``: to FILE, or to standard output without ``-o``;
- ``mcap``: a ROS 2 bag (rosbag2 folder: ``metadata.yaml`` and ``NAME.mcap``), FILE being the
  folder (default ``run-RUN-poses``), which is what evo reads; ``-o NAME.mcap`` writes only
  the MCAP file (what ``GET /api/runs/RUN/poses.mcap`` serves: Foxglove, ``ros2 bag``).

The server modules are imported only when the command runs (``groundgazer`` never imports the
web stack at import time).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path
from typing import TextIO

from groundgazer.cli.serve import make_settings
from groundgazer.errors import GroundGazerError

FORMATS = ("csv", "tum", "mcap")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "export",
        help="write a stored run's poses as CSV, TUM or a ROS 2 bag (MCAP)",
        description="Write the poses of run RUN from the server's database: the pose CSV, a TUM "
        "trajectory, or a ROS 2 bag in MCAP (topics /groundgazer/pose, "
        "/groundgazer/pose_with_covariance, /groundgazer/status; frame 'floor').",
    )
    parser.add_argument("run", metavar="RUN", type=int, help="the run's id")
    parser.add_argument("--format", choices=FORMATS, default="csv", help="default csv")
    parser.add_argument(
        "-o",
        "--output",
        metavar="FILE",
        help="csv/tum: the file (default: standard output); mcap: the bag folder "
        "(default run-RUN-poses), or NAME.mcap for the MCAP file alone",
    )
    parser.add_argument(
        "--data-dir",
        metavar="D",
        help="the server's data directory (default ./groundgazer-data, or GG_DATA_DIR)",
    )
    parser.set_defaults(func=run)


def open_database(settings):
    """The engine on the server's database at the newest schema; a one-line error where there
    is no database (a SQLite data dir without one is not made up)."""
    import sqlalchemy.exc

    from server.db import create_db_engine, init_db

    if settings.database_url is None and not settings.db_path.is_file():
        raise GroundGazerError(
            f"no database at {settings.db_path} (give the server's --data-dir, or GG_DATABASE_URL)"
        )
    engine = create_db_engine(settings.db_url)
    try:
        init_db(engine)
    except sqlalchemy.exc.OperationalError as exc:
        engine.dispose()
        reason = str(exc.orig).strip().splitlines()[0] if exc.orig else str(exc)
        raise GroundGazerError(f"cannot open the database: {reason}") from None
    return engine


def write_text(engine, run_id: int, fmt: str, out: TextIO) -> int:
    """The CSV or TUM export of the run to ``out`` (as the HTTP export streams it); returns the
    number of rows read."""
    from sqlmodel import Session

    from server import crud
    from server.crud import PoseQuery
    from server.pose_text import CSV_HEADER, TUM_HEADER, csv_lines, tum_text

    header, render = (CSV_HEADER, csv_lines) if fmt == "csv" else (TUM_HEADER, tum_text)
    out.write(header)
    count = 0
    with Session(engine) as session:
        for rows in crud.iter_pose_rows(session, PoseQuery(run_id)):
            out.write(render(rows))
            count += len(rows)
    return count


def write_bag(engine, run_id: int, output: Path) -> str:
    """The run's bag at ``output`` (a folder, or a ``.mcap`` file alone); returns a summary."""
    from sqlmodel import Session

    from groundgazer.rosbag import bag_storage_file, write_pose_bag
    from server import crud
    from server.crud import PoseQuery

    if output.exists():
        raise GroundGazerError(f"-o {output}: exists already (a bag is never overwritten)")
    single_file = output.suffix == ".mcap"
    folder = Path(tempfile.mkdtemp(prefix="gg-bag-")) / output.stem if single_file else output
    try:
        with Session(engine) as session:
            summary = write_pose_bag(crud.iter_poses(session, PoseQuery(run_id)), folder)
        if single_file:
            shutil.move(bag_storage_file(folder), output)
    finally:
        if single_file:
            shutil.rmtree(folder.parent, ignore_errors=True)
    counts = ", ".join(f"{n} on {topic}" for topic, n in summary.messages.items())
    return f"wrote {output}{'' if single_file else '/'}: {counts}"


def run(args: argparse.Namespace) -> int:
    from sqlmodel import Session

    from server import crud

    settings = make_settings(**({"data_dir": Path(args.data_dir)} if args.data_dir else {}))
    engine = open_database(settings)
    try:
        with Session(engine) as session:
            if crud.get_run(session, run_id=args.run) is None:
                raise GroundGazerError(f"no run {args.run} in the database")
        if args.format == "mcap":
            output = Path(args.output or f"run-{args.run}-poses")
            print(write_bag(engine, args.run, output), file=sys.stderr)
        elif args.output:
            with open(args.output, "w", encoding="utf-8", newline="") as out:
                write_text(engine, args.run, args.format, out)
        else:
            write_text(engine, args.run, args.format, sys.stdout)
    finally:
        engine.dispose()
    return 0
