"""A forked process that imports its modules now and runs one call later.

A tool whose last step needs a slow import (matplotlib: about 0.9 s) forks it at its
start: the import then runs on the core the tool's own first steps (reading a bag, a
first fit) leave idle, and the call itself beside whatever the tool does after handing
it over. The call's arguments and result travel by pipe (pickled), so they are plain
data. The process is a multiprocessing child: :func:`.interrupt.end_children` ends it
on Ctrl-C or ``kill``, and closing the :class:`Background` ends it otherwise. Where a
process may not be forked (a daemonic process, or one with other threads running) the call
runs in the caller, when its result is asked for.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import threading
import traceback
from collections.abc import Callable
from multiprocessing.connection import Connection
from types import TracebackType
from typing import Any


def may_fork() -> bool:
    """Whether this process may fork a worker. A daemonic process (a Dask worker's under
    its nanny, a pool's) may not have children, and a fork beside other threads (a Dask
    worker's, a test runner's) copies the locks they hold: the child can hang on one
    before its first bytecode."""
    return not mp.current_process().daemon and threading.active_count() == 1


class BackgroundError(RuntimeError):
    """The call failed in the background process (its traceback is the message)."""


def _serve(conn: Connection, prepare: Callable[[], object] | None) -> None:
    if prepare is not None:
        prepare()
    try:
        fn, args = conn.recv()
    except EOFError:  # closed without a call
        return
    try:
        out = (True, fn(*args))
    except BaseException:  # reported to the caller, who raises it
        out = (False, traceback.format_exc())
    conn.send(out)


class Background:
    """``with Background(prepare) as bg: ...; bg.submit(fn, *args); bg.result()``.

    ``prepare()`` (e.g. the imports ``fn`` needs) runs in the forked process from the
    start; ``fn`` must be picklable (a module-level function), and so must its arguments
    and result."""

    def __init__(self, prepare: Callable[[], object] | None = None) -> None:
        self._submitted = False
        self._call: tuple[Callable[..., Any], tuple[Any, ...]] | None = None
        self._proc: Any = None
        if not may_fork():  # the call then runs here, when its result is asked for
            return
        ctx = mp.get_context('fork')
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, prepare), daemon=True)
        self._proc.start()
        child.close()

    def submit(self, fn: Callable[..., Any], *args: Any) -> None:
        if self._submitted:
            msg = 'a Background process runs one call'
            raise RuntimeError(msg)
        self._submitted = True
        if self._proc is None:
            self._call = (fn, args)
        else:
            self._conn.send((fn, args))

    def result(self) -> Any:
        """The call's return value; :class:`BackgroundError` if it raised or the process
        ended without answering."""
        if self._call is not None:  # no process: run here
            fn, args = self._call
            try:
                return fn(*args)
            except Exception as err:
                raise BackgroundError(traceback.format_exc()) from err
        try:
            ok, value = self._conn.recv()
        except EOFError as err:
            msg = f'the background process ended without an answer (exit {self._proc.exitcode})'
            raise BackgroundError(msg) from err
        if not ok:
            raise BackgroundError(value)
        return value

    def close(self) -> None:
        """End the process: at once if it has no call to finish or answer."""
        if self._proc is None:
            return
        self._conn.close()
        if not self._submitted:  # only preparing: nothing of it to keep
            self._proc.kill()
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()

    def __enter__(self) -> Background:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        with contextlib.suppress(Exception):
            self.close()
