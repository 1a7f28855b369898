"""Ending a tool on Ctrl-C (SIGINT) or ``kill`` (SIGTERM): one line and the conventional
exit status (128 + the signal: 130, 143), its own worker processes ended with it, and no
traceback.

The signal raises :class:`Interrupted` (a KeyboardInterrupt) in the main thread, so
``finally`` blocks and context managers run: a half-written output folder is removed
(:mod:`.outdir`) and the earlier one stays. Forked pool workers inherit the handler; in
them it ends the worker at once, and the tool's process ends those still running before
it unwinds (a pool's shutdown would otherwise wait for the jobs queued).
"""

from __future__ import annotations

import contextlib
import functools
import multiprocessing as mp
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from types import FrameType
from typing import ParamSpec

P = ParamSpec('P')
SIGNALS = (signal.SIGINT, signal.SIGTERM)
STUCK_S = 5.0  # [s] longest unwinding after an interrupt before the process is ended


class Interrupted(KeyboardInterrupt):
    """A SIGINT or SIGTERM arrived; :attr:`code` is the exit status it calls for."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def code(self) -> int:
        return 128 + self.signum

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name


def end_children(timeout: float = 5.0) -> None:
    """End this process's multiprocessing children (SIGTERM, then SIGKILL)."""
    kids = mp.active_children()
    for k in kids:
        with contextlib.suppress(Exception):
            k.terminate()
    for k in kids:
        k.join(timeout)
        if k.is_alive():
            k.kill()
            k.join(timeout)


@contextlib.contextmanager
def interruptible(
    children: bool = True, stuck: Callable[[int], None] | None = None
) -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`Interrupted` while the block runs (main thread
    only: elsewhere, such as a Dask worker's task thread, nothing is installed). With
    ``children``, this process's multiprocessing children are ended first, and should
    the unwinding not end the process within :data:`STUCK_S` seconds (a process pool
    whose workers were ended can hang in its shutdown), ``stuck(signum)`` is called from
    a watchdog thread (it should end the process)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    own = os.getpid()

    def handler(signum: int, frame: FrameType | None) -> None:
        if os.getpid() != own:  # a forked worker: no unwinding, no traceback
            os._exit(128 + signum)
        if children:
            end_children()
            if stuck is not None:
                watchdog = threading.Timer(STUCK_S, stuck, (signum,))
                watchdog.daemon = True  # an unwinding that ends the process ends it too
                watchdog.start()
        raise Interrupted(signum)

    before = {s: signal.signal(s, handler) for s in SIGNALS}
    try:
        yield
    finally:
        for s, h in before.items():
            signal.signal(s, h)


def tool_main(
    prog: str, note: str = 'earlier outputs are left as they were', children: bool = True
) -> Callable[[Callable[P, int]], Callable[P, int]]:
    """Decorate a tool's ``main``: an interrupt ends it with ``PROG: interrupted (SIGTERM);
    NOTE`` on stderr and status 130 / 143."""

    def wrap(main: Callable[P, int]) -> Callable[P, int]:
        @functools.wraps(main)
        def run(*args: P.args, **kwargs: P.kwargs) -> int:
            said = threading.Lock()  # one line, from the unwinding or the watchdog

            def stuck(signum: int) -> None:
                if said.acquire(blocking=False):
                    name = signal.Signals(signum).name
                    print(f'{prog}: interrupted ({name}); {note}', file=sys.stderr, flush=True)
                sys.stderr.flush()
                os._exit(128 + signum)

            try:
                with interruptible(children, stuck):
                    return main(*args, **kwargs)
            except Interrupted as err:
                # what the tool added on its way out (where a partial output is kept)
                extra = str(err.args[0] if err.args else '').removeprefix(err.name).lstrip('; ')
                if said.acquire(blocking=False):
                    print(f'{prog}: interrupted ({err.name}); {extra or note}', file=sys.stderr)
                return err.code

        return run

    return wrap
