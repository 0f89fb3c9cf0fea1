"""A throwaway PostgreSQL server for the tests and the server benchmark: ``initdb`` + ``pg_ctl``
on a temporary folder, stopped and deleted afterwards.

It listens on a unix socket in that folder only (``listen_addresses = ''``): no TCP port to
collide with another engineer's server or to be reached from outside.  Trust authentication
(only this machine's users can reach the socket).  ``fast=True`` (tests) switches ``fsync``
off: a crash may corrupt this cluster, which nobody keeps; the benchmark runs with the
defaults a lab server has.  The binaries come from Debian's ``postgresql`` package
(``/usr/lib/postgresql/<version>/bin``, ``scripts/test`` installs it).  As root (CI) the
server runs as the ``postgres`` user the package creates: ``initdb`` refuses root.
"""

from __future__ import annotations

import os
import pwd
import shutil
import subprocess
import tempfile
from pathlib import Path

import psycopg

BIN_GLOB = "/usr/lib/postgresql/*/bin"
SUPERUSER = "groundgazer"
PORT = 5432  # names the socket file only: nothing listens on TCP


def find_bin_dir() -> Path | None:
    """The newest ``/usr/lib/postgresql/<version>/bin`` holding initdb and pg_ctl, or None."""
    candidates = [
        path
        for path in Path("/").glob(BIN_GLOB.lstrip("/"))
        if (path / "initdb").is_file() and (path / "pg_ctl").is_file()
    ]
    return max(candidates, key=lambda p: int(p.parent.name), default=None)


class ThrowawayPostgres:
    """``with ThrowawayPostgres() as server: server.create_database("x")`` ->
    ``server.url("x")`` is a ``postgresql+psycopg://`` URL of a fresh database."""

    def __init__(self, bin_dir: Path | None = None, *, fast: bool = True) -> None:
        found = bin_dir or find_bin_dir()
        if found is None:
            raise FileNotFoundError(
                f"no PostgreSQL server binaries under {BIN_GLOB} (apt-get install postgresql)"
            )
        self.bin_dir = found
        self.fast = fast
        self.folder: Path | None = None

    @property
    def socket_dir(self) -> Path:
        if self.folder is None:
            raise RuntimeError("the server is not started")
        return self.folder

    def url(self, database: str = "postgres") -> str:
        return f"postgresql+psycopg://{SUPERUSER}@/{database}?host={self.socket_dir}&port={PORT}"

    def _run(self, *args: str) -> None:
        user = "postgres" if os.geteuid() == 0 else None
        result = subprocess.run(
            [str(self.bin_dir / args[0]), *args[1:]],
            user=user,
            capture_output=True,
            text=True,
            cwd=self.socket_dir,
            check=False,
        )
        if result.returncode != 0:
            raise RuntimeError(
                f"{args[0]} failed ({result.returncode}): {result.stderr.strip() or result.stdout.strip()}"
            )

    def start(self) -> None:
        """initdb and start; on failure nothing is left behind."""
        self.folder = Path(tempfile.mkdtemp(prefix="gg-pg-"))
        try:
            self._start()
        except BaseException:
            self.stop()
            raise

    def _start(self) -> None:
        assert self.folder is not None
        if os.geteuid() == 0:
            try:
                owner = pwd.getpwnam("postgres")
            except KeyError:
                raise RuntimeError(
                    "running as root, but there is no 'postgres' user to run the server as "
                    "(Debian's postgresql package creates it)"
                ) from None
            os.chown(self.folder, owner.pw_uid, owner.pw_gid)
        data = self.folder / "data"
        self._run(
            "initdb", "-D", str(data), "-U", SUPERUSER, "-A", "trust", "-E", "UTF8", "--no-sync"
        )
        settings = {
            "listen_addresses": "''",
            "unix_socket_directories": f"'{self.folder}'",
            "port": str(PORT),
            "max_connections": "200",  # every test app holds a pool
        }
        if self.fast:
            settings |= {"fsync": "off", "synchronous_commit": "off", "full_page_writes": "off"}
        with (data / "postgresql.conf").open("a") as conf:
            conf.writelines(f"{key} = {value}\n" for key, value in settings.items())
        self._run("pg_ctl", "-D", str(data), "-l", str(self.folder / "server.log"), "-w", "start")

    def stop(self) -> None:
        if self.folder is None:
            return
        try:
            if (self.folder / "data" / "postmaster.pid").exists():
                self._run(
                    "pg_ctl", "-D", str(self.folder / "data"), "-m", "immediate", "-w", "stop"
                )
        finally:
            shutil.rmtree(self.folder, ignore_errors=True)
            self.folder = None

    def _admin(self, statement: str) -> None:
        with psycopg.connect(
            host=str(self.socket_dir), port=PORT, user=SUPERUSER, dbname="postgres", autocommit=True
        ) as connection:
            connection.execute(statement)

    def create_database(self, name: str) -> str:
        """A new empty database ``name``; returns its URL."""
        self._admin(f'CREATE DATABASE "{name}" TEMPLATE template0')
        return self.url(name)

    def drop_database(self, name: str) -> None:
        """Drop ``name``, ending connections still open on it."""
        self._admin(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')

    def __enter__(self) -> ThrowawayPostgres:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def main() -> None:
    """``python -m tests.postgres``: a scratch server until Ctrl+C (docs/server.md, "Changing
    the schema"); prints the URL of its empty database ``scratch``."""
    import time

    with ThrowawayPostgres() as server:
        print(server.create_database("scratch"), flush=True)
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            pass


if __name__ == "__main__":
    main()
