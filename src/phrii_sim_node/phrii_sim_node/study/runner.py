"""Run units as Dask tasks and keep one result file per unit.

Layout of a study's output folder::

    results/ID.json   the unit's result (written last, atomically: it exists = done)
    units/ID/         the tool's own outputs for the unit (renamed in whole before that)
    failed/ID.txt     the one-line reason of a unit that failed (gone once it succeeds)
    failed/ID.traceback.txt  beside it: the traceback or the tool's error output

Workers compute; only this process writes, so a worker killed mid-task leaves nothing
behind (Dask reschedules the task on another worker) and the output folder needs no file
system shared with the workers. The workers must see the units' inputs (bags, maps).
"""

from __future__ import annotations

import fcntl
import json
import logging
import time
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from ..io.outdir import output_folder
from ..io.yamlio import write_text_atomic
from .errors import StudyError
from .spec import Unit

#: what an executor returns for a unit: ok, error (one line), result (JSON-able),
#: files {relative path: bytes}, worker {host, pid}, elapsed_s
Outcome = dict[str, Any]
Executor = Callable[[Unit], Outcome]


class Store:
    """The result files of one output folder."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.results = out / 'results'
        self.units = out / 'units'
        self.failed = out / 'failed'

    def result_path(self, unit: Unit) -> Path:
        return self.results / f'{unit.id}.json'

    def read(self, unit: Unit) -> dict[str, Any] | None:
        p = self.result_path(unit)
        if not p.exists():
            return None
        try:
            doc: dict[str, Any] = json.loads(p.read_text())
        except (OSError, ValueError) as err:
            msg = f'{p}: not a result file ({err}); move it away to re-run the unit'
            raise StudyError(msg) from err
        return doc

    def split(self, units: list[Unit]) -> tuple[list[Unit], list[Unit]]:
        """(done, to do); a result made by a different spec stops the run before it starts."""
        done, todo = [], []
        for u in units:
            doc = self.read(u)
            if doc is None:
                todo.append(u)
            elif doc.get('unit', {}).get('digest') != u.digest:
                msg = (
                    f'unit {u.id}: {self.result_path(u)} was made by a different spec; move it '
                    'away or give the unit a new id'
                )
                raise StudyError(msg)
            else:
                done.append(u)
        return done, todo

    def write(self, unit: Unit, outcome: Outcome) -> None:
        """The unit's files (one rename), then its result file (atomic)."""
        files: dict[str, bytes] = outcome.get('files', {})
        self.units.mkdir(parents=True, exist_ok=True)
        dest = self.units / unit.id
        if files:
            # whole or not at all, also over a folder left by a run stopped between the
            # swap and the result file
            with output_folder(dest, ('*', '.*'), 'phrii-batch') as tmp:
                for rel, data in files.items():
                    p = (tmp / rel).resolve()
                    if tmp.resolve() not in p.parents:
                        msg = f'unit {unit.id}: file {rel!r} would land outside its folder'
                        raise StudyError(msg)
                    p.parent.mkdir(parents=True, exist_ok=True)
                    p.write_bytes(data)
        doc = {
            'unit': {**unit.doc(), 'digest': unit.digest},
            'result': outcome['result'],
            'files': sorted(files),
            'worker': outcome.get('worker', {}),
            'elapsed_s': outcome.get('elapsed_s'),
            'finished_unix_s': time.time(),
        }
        write_text_atomic(self.result_path(unit), json.dumps(doc, indent=1, sort_keys=True) + '\n')
        (self.failed / f'{unit.id}.txt').unlink(missing_ok=True)
        (self.failed / f'{unit.id}.traceback.txt').unlink(missing_ok=True)

    def fail(self, unit: Unit, reason: str, detail: str = '') -> None:
        write_text_atomic(self.failed / f'{unit.id}.txt', reason + '\n')
        tb = self.failed / f'{unit.id}.traceback.txt'
        if detail:
            write_text_atomic(tb, detail if detail.endswith('\n') else detail + '\n')
        else:
            tb.unlink(missing_ok=True)

    def records(self, units: list[Unit]) -> list[dict[str, Any]]:
        return [d for d in (self.read(u) for u in units) if d is not None]


@contextmanager
def _lock(out: Path) -> Iterator[None]:
    """One run per output folder at a time (two would race for the same units)."""
    out.mkdir(parents=True, exist_ok=True)
    f: IO[str] = (out / '.lock').open('w')
    try:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            msg = f'{out}: another phrii-batch run is using this folder'
            raise StudyError(msg) from None
        yield
    finally:
        f.close()


def _distributed() -> Any:
    # imported when a run starts (it takes a second), and untyped: Any
    import dask.distributed

    return dask.distributed


def default_workers() -> int:
    """Worker processes of the embedded cluster: the cores this process may use (CPU
    affinity and cgroup quotas counted, as Dask counts them)."""
    from dask.system import CPU_COUNT

    return max(1, int(CPU_COUNT))


@dataclass
class Cluster:
    """Where the units run: an existing scheduler (``scheduler`` address or
    ``scheduler_file``), else an embedded local cluster of ``workers`` processes."""

    scheduler: str | None = None
    scheduler_file: Path | None = None
    workers: int | None = None
    dashboard: bool = False  # the embedded cluster's dashboard, on 127.0.0.1 (any free port)
    wait_workers: float = 60.0  # [s] longest wait for a first worker

    def check(self) -> None:
        """Refuse what cannot be honoured, before anything starts."""
        if self.scheduler and self.scheduler_file:
            msg = '--scheduler and --scheduler-file: give one of them'
            raise StudyError(msg)
        if self.workers is not None and self.workers < 1:
            msg = f'--workers {self.workers}: needs at least 1'
            raise StudyError(msg)
        if self.workers is not None and (self.scheduler or self.scheduler_file):
            msg = (
                f'--workers {self.workers}: the embedded cluster only; a running scheduler '
                'has the workers started for it (dask worker --nworkers N)'
            )
            raise StudyError(msg)
        if self.dashboard and (self.scheduler or self.scheduler_file):
            msg = '--dashboard: the embedded cluster only (a running scheduler has its own)'
            raise StudyError(msg)
        if self.scheduler_file is not None and not self.scheduler_file.is_file():
            msg = f'--scheduler-file {self.scheduler_file}: no such file'
            raise StudyError(msg)
        if not self.wait_workers > 0.0:
            msg = f'--wait-workers {self.wait_workers}: needs a positive time [s]'
            raise StudyError(msg)


@contextmanager
def connect(cluster: Cluster, log: Callable[[str], None] = print) -> Iterator[Any]:
    """A Dask client with at least one worker: on the running cluster ``cluster`` names,
    else on a local cluster of worker processes (one thread each: a unit is a
    single-threaded solver run) on loopback. No worker within ``wait_workers`` seconds
    raises StudyError."""
    dist = _distributed()
    Client, LocalCluster = dist.Client, dist.LocalCluster
    if cluster.scheduler or cluster.scheduler_file:
        where = cluster.scheduler or f'the scheduler in {cluster.scheduler_file}'
        try:
            if cluster.scheduler_file is not None:
                client = Client(scheduler_file=str(cluster.scheduler_file), timeout='10s')
            else:
                client = Client(cluster.scheduler, timeout='10s')
        except (OSError, TimeoutError, ValueError, KeyError) as err:
            msg = f'Could not reach the Dask scheduler at {where}: {err}'
            raise StudyError(msg) from err
        try:
            _wait_for_workers(client, where, cluster.wait_workers, log)
            yield client
        finally:
            client.close()
        return
    local = LocalCluster(
        n_workers=cluster.workers or default_workers(),
        threads_per_worker=1,
        processes=True,
        host='127.0.0.1',
        # the scheduler's HTTP server (health checks, and the dashboard when asked for)
        # on loopback too, any free port
        dashboard_address='127.0.0.1:0' if cluster.dashboard else None,
        scheduler_kwargs={} if cluster.dashboard else {'dashboard_address': '127.0.0.1:0'},
        silence_logs=logging.ERROR,
    )
    try:
        with Client(local) as client:
            yield client
    finally:
        local.close()


def _wait_for_workers(client: Any, where: str, timeout: float, log: Callable[[str], None]) -> None:
    if client.scheduler_info().get('workers'):
        return
    log(f'waiting up to {timeout:g} s for a Dask worker to join {where} (none yet)')
    try:
        client.wait_for_workers(1, timeout=timeout)
    except TimeoutError as err:
        msg = (
            f'no Dask worker joined {where} within {timeout:g} s (start some: dask worker '
            'ADDRESS; or --wait-workers S)'
        )
        raise StudyError(msg) from err


@dataclass
class RunReport:
    total: int
    done_before: int
    ran: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    wall_s: float = 0.0


@dataclass
class Policy:
    """Per unit: Dask retries after a failure (a failure on bad input fails again), and a
    time limit [s] (None: none)."""

    retries: int = 0
    timeout: float | None = None


def _outcome_of(fut: Any) -> tuple[Outcome | None, str, str]:
    """(outcome, reason, detail): the result of a finished task, or why it failed."""
    try:
        return fut.result(), '', ''
    except Exception as err:  # the task raised, or killed its workers too often
        detail = str(getattr(err, 'detail', '') or '')
        if not detail:
            tb = fut.traceback()
            detail = ''.join(traceback.format_exception(type(err), err, tb))
        reason = ' '.join(str(err).split()) or type(err).__name__
        if not hasattr(err, 'detail'):
            reason = f'{type(err).__name__}: {reason}'
        return None, reason, detail


def _status(client: Any, keys: set[str]) -> int:
    """How many of ``keys`` a worker is running now."""
    try:
        busy = client.processing()
    except Exception:  # the scheduler is busy or going: no count this time
        return -1
    return sum(1 for ks in busy.values() for k in ks if k in keys)


def run_units(
    units: list[Unit],
    out: Path,
    execute: Callable[..., Outcome],
    cluster: Cluster | None = None,
    log: Callable[[str], None] = print,
    policy: Policy | None = None,
    progress_s: float = 10.0,
) -> RunReport:
    """Run the units not done yet as Dask tasks; write each result as it arrives. Logs
    what was submitted, a line every ``progress_s`` seconds (running, done, failed), and
    each unit as it ends."""
    dist = _distributed()
    cluster = cluster or Cluster()
    policy = policy or Policy()
    t0 = time.perf_counter()
    store = Store(out)
    with _lock(out):
        done, todo = store.split(units)
        rep = RunReport(len(units), len(done))
        if done:
            log(f'{len(done)} of {len(units)} units already done (skipped)')
        if not todo:
            return rep
        with connect(cluster, log) as client:
            if client.dashboard_link and (
                cluster.dashboard or cluster.scheduler_file or cluster.scheduler
            ):
                log(f'dashboard: {client.dashboard_link}')
            by_key = {}
            for u in todo:
                # the key names the spec: two runs of one unit on one cluster share the task
                fut = client.submit(
                    execute,
                    u,
                    policy.timeout,
                    key=f'phrii-{u.id}-{u.digest}',
                    pure=False,
                    retries=policy.retries,
                )
                by_key[fut.key] = (u, fut)
            n = len(todo)
            log(f'submitted {n}/{n} units to {len(client.scheduler_info()["workers"])} worker(s)')
            pending = set(by_key)
            seq = dist.as_completed([f for _, f in by_key.values()])
            next_line = time.monotonic() + progress_s
            while pending:
                batch = _next(seq, min(1.0, progress_s))
                for fut in batch:
                    u, _ = by_key[fut.key]
                    pending.discard(fut.key)
                    outcome, reason, detail = _outcome_of(fut)
                    if outcome is not None:
                        store.write(u, outcome)
                        rep.ran.append(u.id)
                        log(f'done {u.id} ({outcome.get("elapsed_s", 0.0):.1f} s)')
                    else:
                        store.fail(u, reason, detail)
                        rep.failed[u.id] = reason
                        log(f'FAILED {u.id}: {reason}')
                    fut.release()
                if pending and time.monotonic() >= next_line:
                    running = _status(client, pending)
                    r = f'{running} running, ' if running >= 0 else ''
                    log(
                        f'{r}{len(rep.ran)} done, {len(rep.failed)} failed, '
                        f'{len(pending)} to go of {n} ({time.perf_counter() - t0:.0f} s)'
                    )
                    next_line = time.monotonic() + progress_s
    rep.wall_s = time.perf_counter() - t0
    return rep


def _next(seq: Any, timeout: float) -> list[Any]:
    """The futures that finished within ``timeout`` seconds (maybe none)."""
    got: list[Any] = []
    deadline = time.monotonic() + timeout
    while not got and time.monotonic() < deadline:
        got = seq.next_batch(block=False)
        if not got:
            time.sleep(0.05)
    return list(got)
