"""phrii-batch: the units of a study file as Dask tasks, one result file per unit.

    phrii-batch STUDY.yaml --out DIR [--workers N | --scheduler tcp://HOST:PORT |
                --scheduler-file FILE] [--retries N] [--unit-timeout S] [--dry-run]

By default an embedded cluster (local worker processes, one per usable core, on
127.0.0.1); --scheduler or --scheduler-file runs on an existing cluster (dask scheduler
and dask worker, see docs/batch.md). A re-run skips the units whose result file exists.
Writes DIR/results/ID.json and DIR/units/ID/ per unit, DIR/failed/ID.txt (and
ID.traceback.txt) for a unit that failed, then DIR/summary.csv, summary.png and, for null
sessions, null_suite.csv. Bad input ends with one line on stderr and exit status 1 (also
when a unit failed: the others are written); an interrupt keeps what is written (exit
status 130 for Ctrl-C, 143 for SIGTERM).
"""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Sequence
from pathlib import Path

from ..io.interrupt import Interrupted, interruptible
from ..study.errors import StudyError
from ..study.runner import Cluster, Policy, Store, run_units
from ..study.spec import load_study
from ..study.summary import write_summary
from .units import execute


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog='phrii-batch',
        description=__doc__.split('\n')[0],
        epilog='\n\n'.join(__doc__.split('\n\n')[2:]),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument('study', type=Path, help='study file (YAML) listing the units')
    ap.add_argument('--out', type=Path, required=True, help='output folder (resumable)')
    ap.add_argument('--scheduler', help='address of a running Dask scheduler (default: local)')
    ap.add_argument(
        '--scheduler-file', type=Path, help='the scheduler file of a running Dask scheduler'
    )
    ap.add_argument(
        '--workers', type=int, help='embedded cluster: worker processes (default: usable cores)'
    )
    ap.add_argument(
        '--dashboard', action='store_true', help='embedded cluster: serve the Dask dashboard'
    )
    ap.add_argument(
        '--wait-workers',
        type=float,
        default=60.0,
        metavar='S',
        help='longest wait for a first worker [s] (default 60)',
    )
    ap.add_argument(
        '--retries', type=int, default=0, help='runs again of a failed unit (default 0)'
    )
    ap.add_argument(
        '--unit-timeout', type=float, metavar='S', help='a unit fails after S seconds [s]'
    )
    ap.add_argument(
        '--progress', type=float, default=10.0, metavar='S', help='a status line every S s'
    )
    ap.add_argument('--dry-run', action='store_true', help='list the units and what is done')
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    say = functools.partial(print, flush=True)  # lines appear when piped, too
    try:
        with interruptible(children=False):
            if args.retries < 0:
                msg = f'--retries {args.retries}: needs 0 or more'
                raise StudyError(msg)
            if args.unit_timeout is not None and not args.unit_timeout > 0.0:
                msg = f'--unit-timeout {args.unit_timeout}: needs a positive time [s]'
                raise StudyError(msg)
            cluster = Cluster(
                args.scheduler, args.scheduler_file, args.workers, args.dashboard, args.wait_workers
            )
            cluster.check()
            units = load_study(args.study)
            store = Store(args.out)
            if args.dry_run:
                done, _ = store.split(units)
                for u in units:
                    say(f'{"done" if u in done else "todo"}  {u.kind:13s} {u.id}')
                say(f'{len(done)} of {len(units)} units done')
                return 0
            policy = Policy(args.retries, args.unit_timeout)
            rep = run_units(units, args.out, execute, cluster, say, policy, args.progress)
            written = write_summary(args.out, store.records(units))
    except StudyError as err:
        print(f'phrii-batch: error: {err}', file=sys.stderr)
        return 1
    except Interrupted as err:
        print(
            f'phrii-batch: interrupted ({err.name}); results so far kept in {args.out}',
            file=sys.stderr,
        )
        return err.code
    table = ', '.join(str(p) for p in written)
    say(
        f'phrii-batch: {len(rep.ran)} units run, {rep.done_before} already done, '
        f'{len(rep.failed)} failed of {rep.total} ({rep.wall_s:.1f} s); {table}'
    )
    if rep.failed:
        first = next(iter(rep.failed.items()))
        print(
            f'phrii-batch: error: {len(rep.failed)} unit(s) failed, e.g. {first[0]}: {first[1]} '
            f'(reasons in {args.out}/failed/)',
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
