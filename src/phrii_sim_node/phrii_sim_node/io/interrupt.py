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
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType
from typing import Any, ParamSpec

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


def child_pids() -> list[int]:
    """This process's child processes (every thread's), from ``/proc``."""
    pids: list[int] = []
    for task in Path('/proc/self/task').glob('*'):
        with contextlib.suppress(OSError, ValueError):
            pids += [int(k) for k in (task / 'children').read_text().split()]
    return pids


def _running(pid: int) -> bool:
    """``pid`` exists and is not a zombie (read without reaping it)."""
    try:
        return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0] != 'Z'
    except (OSError, IndexError):
        return False


def end_children(timeout: float = 5.0) -> None:
    """End this process's children (SIGTERM, then SIGKILL): multiprocessing's, and any
    other, such as a worker forked the instant before the signal's handler ran, which
    multiprocessing has not yet registered (left running, it would wait for its pool's
    queue for ever, holding the tool's stdout and stderr open)."""
    kids = mp.active_children()
    known = {k.pid for k in kids}
    others = [pid for pid in child_pids() if pid not in known]
    for k in kids:
        with contextlib.suppress(Exception):
            k.terminate()
    for pid in others:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGTERM)
    for k in kids:
        k.join(timeout)
        if k.is_alive():
            k.kill()
            k.join(timeout)
    deadline = time.monotonic() + timeout
    while (left := [pid for pid in others if _running(pid)]) and time.monotonic() < deadline:
        time.sleep(0.01)
    for pid in left:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)


@contextlib.contextmanager
def interruptible(
    children: bool = True,
    stuck: Callable[[int], None] | None = None,
    received: list[int] | None = None,
) -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`Interrupted` while the block runs (main thread
    only: elsewhere, such as a Dask worker's task thread, nothing is installed). With
    ``children``, this process's multiprocessing children are ended first, and should
    the unwinding not end the process within :data:`STUCK_S` seconds (a process pool
    whose workers were ended can hang in its shutdown), ``stuck(signum)`` is called from
    a watchdog thread (it should end the process). Each signal is appended to
    ``received``: raised where Python cannot propagate it (an at-fork callback, a
    ``__del__``) the Interrupted is lost, and what ends the block then (a pool broken by
    its ended workers) is the signal's doing; Python's note on the lost one is dropped."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    own = os.getpid()

    def handler(signum: int, frame: FrameType | None) -> None:
        if os.getpid() != own:  # a forked worker: no unwinding, no traceback
            os._exit(128 + signum)
        if received is not None:
            received.append(signum)
        if children:
            end_children()
            if stuck is not None:
                watchdog = threading.Timer(STUCK_S, stuck, (signum,))
                watchdog.daemon = True  # an unwinding that ends the process ends it too
                watchdog.start()
        raise Interrupted(signum)

    default_hook = sys.unraisablehook

    def unraisable(u: Any) -> None:
        if not isinstance(u.exc_value, Interrupted):
            default_hook(u)

    before = {s: signal.signal(s, handler) for s in SIGNALS}
    sys.unraisablehook = unraisable
    try:
        yield
    finally:
        sys.unraisablehook = default_hook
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

            def say(signum: int, text: str = note) -> int:
                if said.acquire(blocking=False):
                    name = signal.Signals(signum).name
                    print(f'{prog}: interrupted ({name}); {text}', file=sys.stderr, flush=True)
                return 128 + signum

            def stuck(signum: int) -> None:
                code = say(signum)
                sys.stderr.flush()
                os._exit(code)

            received: list[int] = []
            try:
                with interruptible(children, stuck, received):
                    return main(*args, **kwargs)
            except Interrupted as err:
                # what the tool added on its way out (where a partial output is kept)
                extra = str(err.args[0] if err.args else '').removeprefix(err.name).lstrip('; ')
                return say(err.signum, extra or note)
            except BaseException:
                if not received:
                    raise
                # the signal's Interrupted was lost (see interruptible); this is its doing
                return say(received[0])

        return run

    return wrap
