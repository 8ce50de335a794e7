"""Trials on a Dask distributed cluster (``--scheduler tcp://host:8786`` or ``local:N``).

Before any trial is submitted every worker reports its environment (harvestbot's version, the
hash of its sources, the hash of the configurations it received, the numeric libraries'
versions: :func:`harvestbot.eval.fingerprint.environment`); a worker that differs from the client
stops the run with a message naming it and what differs, because its results would not be the
client's. Each task checks the code version again, for workers that join later.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Generator, Iterator
from typing import TYPE_CHECKING

from harvestbot.core.errors import ConfigurationError
from harvestbot.eval.fingerprint import code_version, differences, environment
from harvestbot.eval.protocol import TrialSpec
from harvestbot.eval.runner import Setups, TrialSetup, one_thread_per_worker, weight
from harvestbot.eval.trial import TrialResult, run_trial

if TYPE_CHECKING:
    from distributed import Client

#: How long to wait for a remote scheduler to answer and for its first worker (s).
CONNECT_TIMEOUT_S = 20.0
LOCAL_PREFIX = "local:"
#: Where a LocalCluster's scheduler serves HTTP: this host only, any free port.
LOCAL_HTTP_ADDRESS = "127.0.0.1:0"


class WorkerMismatchError(ConfigurationError):
    """A worker's code or configuration differs from the client's."""


def parse_scheduler(address: str) -> int | str:
    """The number of local workers for ``local:N``, else the address (``tcp://host:port``)."""
    if address.startswith(LOCAL_PREFIX):
        text = address[len(LOCAL_PREFIX) :]
        if not text.isdigit() or not 1 <= int(text) <= 64:
            raise ConfigurationError(
                f"expected local:N with N from 1 to 64, got {address!r}", key="--scheduler"
            )
        return int(text)
    if "://" not in address:
        raise ConfigurationError(
            f"expected tcp://host:port (a running `dask scheduler`) or local:N, got {address!r}",
            key="--scheduler",
        )
    return address


@contextlib.contextmanager
def connect(address: str) -> Iterator[Client]:
    """A ``distributed.Client`` on the cluster ``address`` names (a LocalCluster of single-
    threaded worker processes for ``local:N``), closed (and the LocalCluster stopped) on exit."""
    target = parse_scheduler(address)
    import distributed  # noqa: F401 (importing it sets its loggers' levels: before ours)

    with _dask_logs_quiet():
        yield from _connected(target)


@contextlib.contextmanager
def _dask_logs_quiet() -> Iterator[None]:
    """Dask logs every connection at INFO; below DEBUG only its warnings reach the command's
    stderr (the progress lines say how the run goes)."""
    log = logging.getLogger("distributed")
    saved = log.level
    if logging.getLogger().getEffectiveLevel() > logging.DEBUG:
        log.setLevel(logging.WARNING)
    try:
        yield
    finally:
        log.setLevel(saved)


def _connected(target: int | str) -> Iterator[Client]:
    from distributed import Client, LocalCluster

    if isinstance(target, int):
        # One thread per worker: a trial is CPU-bound Python, threads would only share the GIL.
        with (
            LocalCluster(
                n_workers=target,
                threads_per_worker=1,
                processes=True,
                # The scheduler always serves HTTP (health, metrics; the dashboard with bokeh):
                # on a free local port, so that two runs or another cluster do not collide.
                dashboard_address=LOCAL_HTTP_ADDRESS,
                silence_logs=logging.ERROR,
            ) as cluster,
            Client(cluster) as client,
        ):
            yield client
        return
    try:
        client = Client(target, timeout=f"{CONNECT_TIMEOUT_S}s")
    except OSError as e:
        raise ConfigurationError(
            f"cannot reach a Dask scheduler at {target}: {e} (start one with `dask scheduler`)",
            key="--scheduler",
        ) from None
    with client:
        try:
            client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
        except TimeoutError:
            raise ConfigurationError(
                f"no worker joined the scheduler at {target} within {CONNECT_TIMEOUT_S:.0f} s "
                f"(start one with `dask worker {target} --nthreads 1`)",
                key="--scheduler",
            ) from None
        yield client


def _environments(setups: Setups) -> dict[str, dict[str, str]]:
    """Run on a worker: its environment for every setup (see the module docstring)."""
    return {name: environment(s.robot, s.config) for name, s in setups.items()}


def check_workers(client: Client, setups: Setups) -> int:
    """Fail fast (WorkerMismatchError) unless every worker's environment is the client's;
    returns the number of workers."""
    mine = _environments(setups)
    try:
        theirs = client.run(_environments, setups)
    except Exception as e:  # the worker could not even import harvestbot or unpickle a setup
        raise WorkerMismatchError(
            f"a worker could not run harvestbot's environment check ({type(e).__name__}: {e}); "
            "every worker needs the same harvestbot installed (docs/evaluation.md)",
            key="--scheduler",
        ) from None
    for worker, envs in sorted(theirs.items()):
        for name, env in envs.items():
            diff = differences(mine[name], env)
            if diff:
                raise WorkerMismatchError(
                    f"worker {worker} differs from this client for configuration {name!r}: "
                    + "; ".join(diff)
                    + " (install the same harvestbot and libraries on every worker)",
                    key="--scheduler",
                )
    return len(theirs)


def _trial_task(spec: TrialSpec, setup: TrialSetup, expected_code: str) -> TrialResult:
    """Run on a worker: one trial, after checking that the worker runs the client's code."""
    here = code_version()
    if here != expected_code:
        raise WorkerMismatchError(
            f"this worker runs harvestbot {here}, the client {expected_code}", key="--scheduler"
        )
    one_thread_per_worker()
    return run_trial(spec, setup.robot, setup.config)


def run_on_cluster(
    address: str,
    pending: list[tuple[int, TrialSpec]],
    setups: Setups,
    expected_code: str,
) -> tuple[Generator[tuple[int, TrialResult]], int]:
    """Submit the pending trials (index, spec) to the cluster; (the results as they finish,
    the number of workers). The environment check runs before this returns."""
    stack = contextlib.ExitStack()
    client = stack.enter_context(connect(address))
    try:
        workers = check_workers(client, setups)
    except BaseException:
        stack.close()
        raise
    return _stream(stack, client, pending, setups, expected_code), workers


def _stream(
    stack: contextlib.ExitStack[None],
    client: Client,
    pending: list[tuple[int, TrialSpec]],
    setups: Setups,
    expected_code: str,
) -> Generator[tuple[int, TrialResult]]:
    from distributed import as_completed

    with stack:
        if not pending:
            return
        # Each setup travels to every worker once, not once per trial.
        shared = {name: client.scatter(s, broadcast=True, hash=False) for name, s in setups.items()}
        futures, index = [], {}
        for i, spec in pending:
            future = client.submit(
                _trial_task,
                spec,
                shared[spec.config],
                expected_code,
                pure=False,
                priority=weight(spec),  # longest first keeps every worker busy to the end
                key=f"trial-{i}-{spec.label.replace(' ', '_')}",
            )
            futures.append(future)
            index[future.key] = i
        for future in as_completed(futures):
            yield index[future.key], future.result()
