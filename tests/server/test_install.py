"""Installs as a user or the Docker image makes them, in fresh venvs (slow: each installs every
dependency; ``.ci/run`` runs them):

- the Dockerfile's own steps (COPY, the RUN's pip commands, ENV, WORKDIR, CMD, HEALTHCHECK),
  read from the Dockerfile, so a change there is tested here;
- a built wheel, installed with pip and started from an empty folder: every page is served
  with no source tree beside it.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from server.testing import free_port

PROJECT_ROOT = Path(__file__).resolve().parents[2]
DOCKERFILE = PROJECT_ROOT / "Dockerfile"
PAGES = {"/": "index.html", "/label": "label.html", "/score": "score.html"}
# RUN commands of the Dockerfile that shape the container, not the install (need root there)
CONTAINER_ONLY_COMMANDS = {"useradd", "mkdir", "chown", "apt-get", "rm"}

pytestmark = pytest.mark.slow


@dataclass
class Dockerfile:
    """The instructions this test replays (continuation lines joined)."""

    copies: list[tuple[str, str]] = field(default_factory=list)  # (source, destination)
    runs: list[str] = field(default_factory=list)
    env: dict[str, str] = field(default_factory=dict)
    workdir: str = "/"
    cmd: list[str] = field(default_factory=list)
    healthcheck: list[str] = field(default_factory=list)

    @classmethod
    def read(cls, path: Path) -> Dockerfile:
        parsed = cls()
        text = path.read_text().replace("\\\n", " ")
        for line in text.splitlines():
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            instruction, _, rest = line.partition(" ")
            instruction = instruction.upper()
            if instruction == "COPY":
                *sources, destination = shlex.split(rest)
                parsed.copies += [(source, destination) for source in sources]
            elif instruction == "RUN":
                parsed.runs.append(rest)
            elif instruction == "ENV":
                parsed.env |= dict(item.split("=", 1) for item in shlex.split(rest))
            elif instruction == "WORKDIR":
                parsed.workdir = rest.strip()
            elif instruction == "CMD":
                parsed.cmd = _exec_form(rest)
            elif instruction == "HEALTHCHECK":
                parsed.healthcheck = _exec_form(rest.partition("CMD ")[2])
        return parsed


def _exec_form(text: str) -> list[str]:
    """A CMD's argv: the exec form (a JSON list) as it is, the shell form through /bin/sh -c."""
    text = text.strip()
    if not text.startswith("["):
        return ["/bin/sh", "-c", text]
    value = json.loads(text)
    if not (isinstance(value, list) and all(isinstance(item, str) for item in value)):
        raise ValueError(f"expected a JSON list of strings, got {text!r}")
    return value


def make_venv(path: Path) -> Path:
    """A fresh venv (no system site-packages); returns its bin folder."""
    subprocess.run([sys.executable, "-m", "venv", str(path)], check=True)
    return path / "bin"


def clean_environment(bin_dir: Path, **extra: str) -> dict[str, str]:
    """What a fresh shell of the image has: no PYTHONPATH or GG_* of this test run."""
    keep = {name: os.environ[name] for name in ("HOME", "LANG", "TMPDIR") if name in os.environ}
    path = f"{bin_dir}{os.pathsep}/usr/local/bin{os.pathsep}/usr/bin{os.pathsep}/bin"
    return {**keep, "PATH": path, "OMP_NUM_THREADS": "1", **extra}


@dataclass
class RunningServer:
    process: subprocess.Popen
    url: str

    def get(self, path: str) -> httpx.Response:
        return httpx.get(self.url + path, timeout=30)

    def stop(self) -> None:
        """SIGTERM, as ``docker stop`` sends; the server shuts down cleanly (uvicorn re-raises the
        signal after its shutdown, so the exit status is -SIGTERM or 0)."""
        self.process.send_signal(signal.SIGTERM)
        try:
            returncode = self.process.wait(30)
        except subprocess.TimeoutExpired:
            self.process.kill()
            raise
        assert returncode in (0, -signal.SIGTERM), f"exit status {returncode}"


def start_server(command: list[str], *, cwd: Path, env: dict[str, str], port: int) -> RunningServer:
    process = subprocess.Popen(command, cwd=cwd, env=env)
    server = RunningServer(process, f"http://127.0.0.1:{port}")
    deadline = time.monotonic() + 120
    while True:
        try:
            if server.get("/health").status_code == 200:
                return server
        except httpx.TransportError:
            pass
        if process.poll() is not None:
            raise AssertionError(f"{command} exited with {process.returncode} before serving")
        if time.monotonic() > deadline:
            process.kill()
            raise AssertionError(f"{command} did not answer /health in 120 s")
        time.sleep(0.5)


def assert_serves_every_page(server: RunningServer) -> None:
    for route, file_name in PAGES.items():
        page = server.get(route)
        assert page.status_code == 200, f"{route}: {page.status_code} {page.text[:200]}"
        assert page.text == (PROJECT_ROOT / "static" / file_name).read_text(encoding="utf-8")
    assert server.get("/static/dashboard.js").status_code == 200
    assert server.get("/static/label/main.js").status_code == 200
    docs = server.get("/docs")
    assert docs.status_code == 200 and "swagger" in docs.text.lower()


def test_the_dockerfiles_install_steps_give_a_server_that_passes_its_healthcheck(tmp_path):
    dockerfile = Dockerfile.read(DOCKERFILE)
    app_dir, data_dir = tmp_path / "app", tmp_path / "data"
    assert dockerfile.workdir == "/app"
    for source, destination in dockerfile.copies:  # COPY ... relative to WORKDIR
        target = app_dir / destination
        if (PROJECT_ROOT / source).is_dir():
            shutil.copytree(
                PROJECT_ROOT / source, target, ignore=shutil.ignore_patterns("__pycache__")
            )
        else:
            target.mkdir(parents=True, exist_ok=True)
            shutil.copy2(PROJECT_ROOT / source, target)
    bin_dir = make_venv(tmp_path / "venv")
    pip_commands = 0
    for run in dockerfile.runs:
        for command in (part.strip() for part in run.split("&&")):
            words = shlex.split(command)
            if words[0] == "pip":
                subprocess.run([str(bin_dir / "python"), "-m", *words], cwd=app_dir, check=True)
                pip_commands += 1
            else:
                assert words[0] in CONTAINER_ONLY_COMMANDS, f"RUN {command}: not replayed here"
    assert pip_commands >= 1
    assert "PYTHONPATH" not in dockerfile.env  # the installed package serves everything
    port, viser_port = free_port(), free_port()
    env = {
        **dockerfile.env,
        "GG_DATA_DIR": str(data_dir),
        "GG_HOST": "127.0.0.1",  # the container's 0.0.0.0 stays in the container
        "GG_PORT": str(port),
        "GG_VISER_PORT": str(viser_port),
    }
    server = start_server(
        dockerfile.cmd, cwd=app_dir, env=clean_environment(bin_dir, **env), port=port
    )
    try:
        healthcheck = [
            part.replace(f":{dockerfile.env['GG_PORT']}/", f":{port}/")
            for part in dockerfile.healthcheck
        ]
        assert (
            subprocess.run(healthcheck, env=clean_environment(bin_dir), timeout=30).returncode == 0
        )
        assert_serves_every_page(server)
    finally:
        server.stop()
    assert (data_dir / "groundgazer.db").is_file()


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The project's wheel, built as a release would be (``python -m build``, isolated)."""
    out = tmp_path_factory.mktemp("dist")
    subprocess.run(
        [sys.executable, "-m", "build", "--wheel", "--outdir", str(out), str(PROJECT_ROOT)],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    (built,) = out.glob("groundgazer-*.whl")
    return built


def test_a_wheel_in_a_fresh_venv_serves_every_page_from_an_empty_folder(tmp_path, wheel):
    bin_dir = make_venv(tmp_path / "venv")
    subprocess.run([str(bin_dir / "python"), "-m", "pip", "install", str(wheel)], check=True)
    empty = tmp_path / "empty"
    empty.mkdir()
    where = subprocess.run(
        [str(bin_dir / "python"), "-c", "import server, groundgazer; print(server.__file__)"],
        cwd=empty,
        env=clean_environment(bin_dir),
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert Path(where.strip()).is_relative_to(tmp_path / "venv")  # not the source tree
    port = free_port()
    command = [str(bin_dir / "groundgazer"), "serve", "--port", str(port), "--no-viser"]
    server = start_server(command, cwd=empty, env=clean_environment(bin_dir), port=port)
    try:
        assert_serves_every_page(server)
    finally:
        server.stop()
    assert (empty / "groundgazer-data" / "groundgazer.db").is_file()  # migrated at start
