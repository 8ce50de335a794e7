"""Shared set-up of the evaluation tests.

- Every test gets its own results cache file (never the user's).
- ``dask_cli_cluster``: a Dask scheduler and one worker started as separate processes with
  Dask's own command line (``dask scheduler`` / ``dask worker``), as on a real cluster; shut
  down at the end of the session.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from harvestbot.eval.cache import CACHE_ENV

#: How long the scheduler and the worker may take to come up (s; slow on a loaded machine).
START_TIMEOUT_S = 40.0
DASK = str(Path(sys.executable).parent / "dask")


@pytest.fixture(autouse=True)
def _own_results_cache(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "eval-trials.sqlite"))


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@pytest.fixture(scope="session")
def dask_cli_cluster(tmp_path_factory) -> Iterator[str]:
    """The address of a running ``dask scheduler`` with one single-threaded ``dask worker``."""
    folder = tmp_path_factory.mktemp("dask")
    info = folder / "scheduler.json"
    logs = [open(folder / f"{name}.log", "wb") for name in ("scheduler", "worker")]  # noqa: SIM115
    common = ["--no-dashboard"]
    scheduler = subprocess.Popen(
        [
            DASK,
            "scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--scheduler-file",
            str(info),
            *common,
        ],
        stdout=logs[0],
        stderr=subprocess.STDOUT,
    )
    processes = [scheduler]
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not info.exists() or not info.read_text().strip():
            if scheduler.poll() is not None or time.monotonic() > deadline:
                pytest.fail(
                    "dask scheduler did not start: " + (folder / "scheduler.log").read_text()
                )
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        worker = subprocess.Popen(
            [
                DASK,
                "worker",
                address,
                "--nthreads",
                "1",
                "--no-nanny",
                "--name",
                "cli-worker",
                *common,
            ],
            stdout=logs[1],
            stderr=subprocess.STDOUT,
        )
        processes.append(worker)
        from distributed import Client

        with Client(address, timeout=f"{START_TIMEOUT_S}s") as client:
            client.wait_for_workers(1, timeout=START_TIMEOUT_S)
        yield address
    finally:
        for p in reversed(processes):
            _stop(p)
        for f in logs:
            f.close()
