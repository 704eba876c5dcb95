"""Real servers for the service tests: `kneesim serve` / `kneesim worker` subprocesses on loopback ports, and
Debian's postgres started for the session. Nothing here is mocked."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from service.client import KneesimClient

REPO = Path(__file__).resolve().parents[2]

# Short heartbeats so a killed worker is noticed in seconds, not the production 30 s.
FAST_ENV = {
    "KNEESIM_HEARTBEAT_INTERVAL_S": "0.5",
    "KNEESIM_HEARTBEAT_TIMEOUT_S": "4",
    "KNEESIM_HARD_STOP_GRACE_S": "10",
    "RERUN_ANALYTICS": "0",
    "PYTHONUNBUFFERED": "1",
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def base_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("KNEESIM_")}
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.update(FAST_ENV)
    env.update(extra)
    return env


def kneesim(
    *args: str, env: dict[str, str], timeout: float = 120, check: bool = True
) -> subprocess.CompletedProcess[str]:
    """Run the real CLI (`python -m service.cli ...`, what the `kneesim` script runs)."""
    result = subprocess.run(
        [sys.executable, "-m", "service.cli", *args],
        env=env,
        cwd=tempfile.gettempdir(),  # not the repo: MuJoCo may drop a MUJOCO_LOG.TXT in the working directory
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if check and result.returncode != 0:
        raise AssertionError(f"kneesim {' '.join(args)} exited {result.returncode}:\n{result.stdout}\n{result.stderr}")
    return result


def require_binary(name: str, *, install: str) -> str:
    """The binary's path; missing → fail under CI (CI=true), skip elsewhere, saying what to install."""
    path = shutil.which(name) or next((str(p) for p in sorted(Path("/usr/lib/postgresql").glob(f"*/bin/{name}"))), None)
    if path is None:
        message = f"{name} not found; install it with: {install}"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    return path


@dataclass
class Process:
    """A `kneesim` subprocess with its log file."""

    args: list[str]
    env: dict[str, str]
    log: Path
    proc: subprocess.Popen[bytes] = field(init=False)

    def start(self) -> Process:
        self._fh = self.log.open("ab")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service.cli", *self.args],
            env=self.env,
            cwd=self.log.parent,
            stdout=self._fh,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        return self

    def log_tail(self, n: int = 60) -> str:
        return "\n".join(self.log.read_text(errors="replace").splitlines()[-n:])

    def stop(self, *, timeout: float = 30) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        # Leave no stray worker processes of this group behind.
        with suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self._fh.close()


@dataclass
class LiveService:
    """`kneesim serve` on a loopback port."""

    data_dir: Path
    env: dict[str, str]
    port: int
    server: Process

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def token(self, name: str) -> str:
        """A new token for owner ``name``, stored in this service's job store.

        Created here with the job store's own functions, what `kneesim token create` runs (service/cli_service.py),
        not through that command: a CLI process costs ~1.5–2 s of imports and the suite creates ~40 tokens. The
        command itself is tested in tests/service/test_cli.py (and `token list` / `revoke` where they are used).
        """
        from service.store.db import engine_for, init_database, session_scope
        from service.store.tokens import create_token

        # Settings.from_env's database for this data dir, unless the service's environment names another one.
        url = self.env.get("KNEESIM_DATABASE_URL") or f"sqlite:///{self.data_dir.expanduser().resolve() / 'kneesim.db'}"
        init_database(url=url)
        try:
            with session_scope(url=url) as session:
                return create_token(session, name=name)
        finally:
            engine_for(url=url).dispose()  # hold no connection to the service's database between tests

    def client(self, token: str | None) -> KneesimClient:
        return KneesimClient(url=self.url, token=token, timeout_s=30)

    def cli_env(self, token: str) -> dict[str, str]:
        return {**self.env, "KNEESIM_URL": self.url, "KNEESIM_TOKEN": token}

    def stop(self) -> None:
        self.server.stop()


def wait_ready(url: str, proc: Process, *, timeout_s: float = 90) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.proc.poll() is not None:
            raise AssertionError(f"server exited {proc.proc.returncode}:\n{proc.log_tail()}")
        try:
            if httpx.get(f"{url}/readyz", timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise AssertionError(f"server not ready after {timeout_s} s:\n{proc.log_tail()}")


def _launch_service(*, data_dir: Path, workers: int, env: dict[str, str] | None = None) -> LiveService:
    """`kneesim serve` started, not yet ready."""
    env = env or base_env()
    port = free_port()
    data_dir.mkdir(parents=True, exist_ok=True)
    server = Process(
        args=["serve", "--port", str(port), "--workers", str(workers), "--data-dir", str(data_dir)],
        env=env,
        log=data_dir / f"serve-{port}.log",
    ).start()
    return LiveService(data_dir=data_dir, env=env, port=port, server=server)


def start_service(*, data_dir: Path, workers: int, env: dict[str, str] | None = None) -> LiveService:
    service = _launch_service(data_dir=data_dir, workers=workers, env=env)
    try:
        wait_ready(service.url, service.server)
    except BaseException:
        service.stop()
        raise
    return service


@contextmanager
def running_service(*, data_dir: Path, workers: int, env: dict[str, str] | None = None) -> Iterator[LiveService]:
    service = start_service(data_dir=data_dir, workers=workers, env=env)
    try:
        yield service
    finally:
        service.stop()


@contextmanager
def running_services(
    *, count: int, data_dir: Path, workers: int, env: dict[str, str] | None = None
) -> Iterator[list[LiveService]]:
    """``count`` API processes on one data dir, launched together and then waited for: their start-up (mostly
    imports, ~10 s each here) overlaps instead of adding up. Stopped in reverse order."""
    services: list[LiveService] = []
    try:
        for _ in range(count):
            services.append(_launch_service(data_dir=data_dir, workers=workers, env=env))
        for service in services:
            wait_ready(service.url, service.server)
        yield services
    finally:
        for service in reversed(services):
            service.stop()


def start_worker(*, data_dir: Path, workers: int, env: dict[str, str]) -> Process:
    """A separate `kneesim worker` (what another machine runs)."""
    return Process(
        args=["worker", "--workers", str(workers), "--data-dir", str(data_dir)],
        env=env,
        log=data_dir / f"worker-{time.monotonic_ns()}.log",
    ).start()


@contextmanager
def postgres_server() -> Iterator[str]:
    """A PostgreSQL server from Debian's binaries on a free loopback port; yields its SQLAlchemy URL.

    pytest-postgresql runs ``pg_ctl`` as the current user, and PostgreSQL refuses to run as root (CI runs as
    root), so as root the server runs as the ``postgres`` user the Debian package creates.
    """
    initdb = require_binary("initdb", install="apt-get install -y postgresql")
    postgres = str(Path(initdb).with_name("postgres"))
    root = Path(tempfile.mkdtemp(prefix="kneesim-pg-"))
    as_user: list[str] = []
    if os.geteuid() == 0:
        shutil.chown(root, user="postgres")
        as_user = ["runuser", "-u", "postgres", "--"]
    data, port = root / "data", free_port()
    subprocess.run(
        [*as_user, initdb, "-D", str(data), "-U", "kneesim", "--auth=trust", "-E", "UTF8"],
        check=True,
        capture_output=True,
        timeout=120,
    )
    log = (root / "postgres.log").open("wb")
    proc = subprocess.Popen(
        [
            *as_user,
            postgres,
            "-D",
            str(data),
            "-p",
            str(port),
            "-k",
            str(root),
            "-c",
            "listen_addresses=127.0.0.1",
            "-c",
            "fsync=off",
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    url = f"postgresql+psycopg://kneesim@127.0.0.1:{port}/postgres"
    try:
        import psycopg

        deadline = time.monotonic() + 60
        while True:
            try:
                psycopg.connect(f"host=127.0.0.1 port={port} user=kneesim dbname=postgres", connect_timeout=2).close()
                break
            except psycopg.OperationalError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise AssertionError((root / "postgres.log").read_text()) from None
                time.sleep(0.2)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()
        shutil.rmtree(root, ignore_errors=True)


def wait_for(predicate, *, timeout_s: float, poll_s: float = 0.1, what: str = "condition"):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(poll_s)
