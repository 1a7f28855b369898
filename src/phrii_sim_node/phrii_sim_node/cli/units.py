"""One batch unit, run by the tool's own entry point (``phrii-gap``, ``phrii-design``,
``phrii-sim straps``) in a scratch folder; what it wrote comes back with a digest of the
answer (what was named or chosen, with intervals) for the study table.

:func:`execute` runs on a Dask worker, also one of several threads: it writes nothing
outside its scratch folder, a tool's output is captured per thread, and a unit that
fails raises :class:`UnitError` (a failed Dask task) with the tool's one line and its
traceback or error output. A worker that dies is replaced by Dask, which runs the task
again; the scratch folder a killed worker left is removed by the next unit run there.
"""

from __future__ import annotations

import contextlib
import csv
import ctypes
import io
import json
import os
import shutil
import socket
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, TextIO

from ..io.outdir import stale_folders
from ..io.yamlio import load_yaml
from ..study.runner import Outcome
from ..study.spec import Unit
from . import design as design_cli
from . import gap as gap_cli
from . import sim as sim_cli

SCRATCH = 'phrii-unit-'  # scratch folders: phrii-unit-PID-XXXX in the temporary folder


class ToolError(RuntimeError):
    """The tool exited non-zero; the message is its last line on stderr."""

    def __init__(self, line: str, detail: str = '') -> None:
        super().__init__(line, detail)
        self.line, self.detail = line, detail

    def __str__(self) -> str:
        return self.line


class UnitError(RuntimeError):
    """A unit failed: its one-line reason, and the traceback or tool output behind it."""

    def __init__(self, reason: str, detail: str = '') -> None:
        super().__init__(reason, detail)
        self.reason, self.detail = reason, detail

    def __str__(self) -> str:
        return self.reason


class UnitTimeoutError(BaseException):
    """Raised inside a unit's thread when its time is up (not an Exception: the tools'
    own ``except Exception`` for a failed fit must not take it)."""


class _PerThread(io.TextIOBase):
    """Stands in for sys.stdout / sys.stderr: a thread that runs a unit writes to its own
    buffer, every other thread to the stream underneath (two units on one multi-threaded
    worker do not see each other's output)."""

    def __init__(self, under: TextIO) -> None:
        self.under = under
        self.local = threading.local()

    def _target(self) -> TextIO:
        buf: TextIO | None = getattr(self.local, 'buf', None)
        return buf if buf is not None else self.under

    def write(self, s: str) -> int:
        return self._target().write(s)

    def flush(self) -> None:
        self._target().flush()

    def writable(self) -> bool:
        return True

    def fileno(self) -> int:
        return self.under.fileno()

    def isatty(self) -> bool:
        return self.under.isatty()

    @property
    def encoding(self) -> str:  # type: ignore[override]
        return self.under.encoding


_INSTALL = threading.Lock()


def _streams() -> tuple[_PerThread, _PerThread]:
    with _INSTALL:  # once per process; idempotent
        if not isinstance(sys.stdout, _PerThread):
            sys.stdout = _PerThread(sys.stdout)
        if not isinstance(sys.stderr, _PerThread):
            sys.stderr = _PerThread(sys.stderr)
        return sys.stdout, sys.stderr


@contextlib.contextmanager
def _captured() -> Iterator[tuple[io.StringIO, io.StringIO]]:
    out, err = io.StringIO(), io.StringIO()
    so, se = _streams()
    so.local.buf, se.local.buf = out, err
    try:
        yield out, err
    finally:
        so.local.buf = se.local.buf = None


def _call(main: Callable[[list[str]], int], argv: Sequence[object]) -> str:
    """Run a tool's ``main``; its stdout, or ToolError with its error line."""
    with _captured() as (out, err):
        try:
            rc = main([str(a) for a in argv])
        except SystemExit as ex:  # argparse rejects an option
            rc = ex.code if isinstance(ex.code, int) else 2
    if rc != 0:
        lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
        raise ToolError(lines[-1] if lines else f'exit status {rc}', err.getvalue())
    return out.getvalue().strip()


def _row(
    quantity: str, value: Any, unit: str = '', low: Any = None, high: Any = None
) -> dict[str, Any]:
    return {'quantity': quantity, 'value': value, 'low': low, 'high': high, 'si_unit': unit}


def _opt(flag: str, value: Any) -> list[str]:
    return [] if value is None else [flag, str(value)]


def _gap_digest(run_dir: Path, message: str) -> dict[str, Any]:
    rep = json.loads((run_dir / 'report.json').read_text())
    named = [s['effect'] for s in rep['selected']]
    ambiguous = list(rep.get('ambiguous_effects', []))
    outcome = rep.get('outcome') or ('named' if named else 'ambiguous' if ambiguous else 'none')
    rows = [
        _row('heldout_rmse_baseline', rep['baseline']['heldout_rmse'], 'sigma'),
        _row('heldout_rmse_after', rep['after']['heldout_rmse'], 'sigma'),
    ]
    for s in rep['selected']:
        for p, v in s['params'].items():
            ci = s.get('ci95', {}).get(p) or [None, None]
            rows.append(_row(f'{s["effect"]}.{p}', v, '', ci[0], ci[1]))
    return {
        'outcome': outcome,
        'named': named,
        'ambiguous': ambiguous,
        'rows': rows,
        'message': message,
    }


def gap_run(p: dict[str, Any], tmp: Path) -> dict[str, Any]:
    argv: list[object] = ['run', *(a for b in p['measured'] for a in ('--measured', b))]
    argv += ['--out', tmp / 'run']
    # one unit per worker process: the units are the parallelism
    argv += ['--jobs', '1', *_opt('--model', p['model']), *_opt('--pick', p['pick'])]
    argv += [] if p['sensitivity'] else ['--no-sensitivity']
    return _gap_digest(tmp / 'run', _call(gap_cli.main, argv))


def null_session(p: dict[str, Any], tmp: Path) -> dict[str, Any]:
    bag, truth = tmp / 'bag', tmp / 'TRUTH.yaml'
    argv: list[object] = ['synth', '--seed', p['seed'], '--out', bag, '--truth', truth]
    argv += ['--protocol', p['protocol'], '--torque-rate', p['torque_rate']]
    argv += ['--effect', p['effect'], *_opt('--model', p['model'])]
    argv += [a for k, v in p['params'].items() for a in ('--param', f'{p["effect"]}.{k}={v}')]
    _call(gap_cli.main, [*argv, *p['synth_args']])
    hidden = load_yaml(truth.read_text())
    run: list[object] = ['run', '--measured', bag, '--out', tmp / 'run', '--jobs', '1']
    run += [*_opt('--model', p['model']), *([] if p['sensitivity'] else ['--no-sensitivity'])]
    out = _gap_digest(tmp / 'run', _call(gap_cli.main, run))
    out['hidden'] = hidden.get('effects', {})
    out['truth'] = {k: v for k, v in hidden.items() if k in ('engine', 'subject')}
    return out


def design(p: dict[str, Any], tmp: Path) -> dict[str, Any]:
    argv: list[object] = [p['map'], '-o', tmp / 'design.yaml', *_opt('-c', p['config'])]
    for flag in ('force', 'moment', 'weight', 'samples', 'seed'):
        argv += _opt(f'--{flag}', p[flag])
    argv += ['--plots', tmp / 'plots'] if p['plots'] else []
    message = _call(design_cli.main, argv)
    doc = load_yaml((tmp / 'design.yaml').read_text())
    rec, ach = doc['recommendation'], doc['achieved']
    spread = doc['uncertainty']['peak_pressure']
    return {
        'outcome': f'{rec["profile"]} gradient {rec["gradient"]:.2f}, '
        f'bias {rec["bias_force_n"]:.2f} N',
        'named': [],
        'rows': [
            _row('profile', rec['profile']),
            _row('gradient', rec['gradient'], '1'),
            _row('bias_force', rec['bias_force_n'], 'N'),
            _row(
                'peak_pressure', ach['peak_pressure_pa'], 'Pa', spread['p05_pa'], spread['p95_pa']
            ),
            _row('displacement', ach['displacement_m'], 'm'),
        ],
        'message': message,
    }


def power_plan(p: dict[str, Any], tmp: Path) -> dict[str, Any]:
    argv: list[object] = [
        'plan',
        '--protocol',
        p['protocol'],
        '--out',
        tmp,
        *_opt('--model', p['model']),
    ]
    argv += [a for e in p['effects'] for a in ('--effect', e)]
    for flag in ('noise_rotation', 'noise_position', 'mocap_rate'):
        argv += _opt('--' + flag.replace('_', '-'), p[flag])
    message = _call(gap_cli.main, argv)
    rep = json.loads((tmp / 'power.json').read_text())
    rows = []
    for e, r in rep['effects'].items():
        # the smallest detectable magnitude lies between the bisection's last two levels
        d, u = r['smallest_detectable'], r['largest_undetectable']
        lo, hi = (None, None) if d is None else sorted((d, u))
        rows.append(_row(f'{e}.{r["parameter"]} detectable', d, '', lo, hi))
    found = [e for e, r in rep['effects'].items() if r['smallest_detectable'] is not None]
    return {
        'outcome': f'{len(found)} of {len(rep["effects"])} effects detectable',
        'named': [],
        'rows': rows,
        'message': message,
    }


def strap_cell(p: dict[str, Any], tmp: Path) -> dict[str, Any]:
    argv: list[object] = ['straps', '--config', p['config'], '--pretensions', p['pretension']]
    argv += ['--stiffness', p['stiffness'], '--moment', p['moment']]
    argv += ['--thickening', p['thickening'], '--out', tmp]
    _call(sim_cli.main, argv)
    (tmp / 'straps.png').unlink(missing_ok=True)  # a one-point plot; the summary plots cells
    with (tmp / 'straps.csv').open() as f:
        row = next(csv.DictReader(f))
    angle = next(k for k in row if k.endswith('_angle_rad'))
    return {
        'outcome': f'{float(row["peak_pressure_pa"]) / 1e3:.1f} kPa peak',
        'named': [],
        'rows': [
            _row(angle.removesuffix('_rad'), float(row[angle]), 'rad'),
            _row('peak_pressure', float(row['peak_pressure_pa']), 'Pa'),
            _row('shear_total', float(row['shear_total_n']), 'N'),
            _row('strap_tension_max', float(row['strap_tension_max_n']), 'N'),
        ],
        'message': '',
    }


RUNNERS: dict[str, Callable[[dict[str, Any], Path], dict[str, Any]]] = {
    'gap_run': gap_run,
    'null_session': null_session,
    'design': design,
    'power_plan': power_plan,
    'strap_cell': strap_cell,
}
#: tool outputs not kept: a null session's bag is made again from its seed
DROP = ('bag/',)


@contextlib.contextmanager
def _deadline(seconds: float | None) -> Iterator[None]:
    """UnitTimeoutError raised in this thread once ``seconds`` have passed (at the next Python
    instruction it runs: a long call into compiled code finishes first)."""
    if not seconds:
        yield
        return
    tid = threading.get_ident()
    done, lock = threading.Event(), threading.Lock()

    def fire() -> None:
        done.wait(seconds)
        with lock:  # never once the block has ended
            if not done.is_set():
                ctypes.pythonapi.PyThreadState_SetAsyncExc(
                    ctypes.c_ulong(tid), ctypes.py_object(UnitTimeoutError)
                )

    timer = threading.Thread(target=fire, daemon=True)
    timer.start()
    try:
        yield
    finally:
        with lock:
            done.set()
        timer.join()


def scratch_folder() -> Path:
    """A new scratch folder; those of worker processes that no longer run are removed."""
    base = Path(tempfile.gettempdir())
    for old in stale_folders(base, SCRATCH):
        shutil.rmtree(old, ignore_errors=True)
    return Path(tempfile.mkdtemp(prefix=f'{SCRATCH}{os.getpid()}-', dir=base))


def execute(unit: Unit, timeout: float | None = None) -> Outcome:
    """Run one unit in a scratch folder (on a Dask worker); see the module docstring.
    ``timeout`` [s]: the unit fails once it has run that long."""
    t0 = time.perf_counter()
    worker = {'host': socket.gethostname(), 'pid': os.getpid()}
    tmp = scratch_folder()
    try:
        with _deadline(timeout):
            result = RUNNERS[unit.kind](unit.params, tmp)
        files = {
            str(p.relative_to(tmp)): p.read_bytes()
            for p in sorted(tmp.rglob('*'))
            if p.is_file() and not str(p.relative_to(tmp)).startswith(DROP)
        }
    except ToolError as err:
        raise UnitError(err.line, err.detail) from None
    except UnitTimeoutError:
        msg = f'timed out after {timeout:g} s (on {worker["host"]}, pid {worker["pid"]})'
        raise UnitError(msg, traceback.format_exc()) from None
    except Exception as err:  # a crash inside a tool: the traceback goes to failed/
        msg = f'{type(err).__name__}: {err}'
        raise UnitError(' '.join(msg.split()), traceback.format_exc()) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    elapsed = time.perf_counter() - t0
    return {'ok': True, 'result': result, 'files': files, 'worker': worker, 'elapsed_s': elapsed}
