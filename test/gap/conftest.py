"""Gap workflow test helpers: synthetic sessions written in tmp directories by
``phrii-gap synth`` (truth models with perturbed priors, mocap noise, jitter and a clock
offset) and the workflow run on them. TRUTH.yaml is read and deleted before every run, so
the workflow cannot read it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest
from phrii_sim_node.cli import gap as cli
from phrii_sim_node.io.yamlio import load_yaml


def synth(
    tmp: Path,
    effects: Sequence[str],
    seed: int,
    extra: Sequence[str] = (),
    protocol: str = 'short',
    name: str = 'bag',
) -> tuple[Path, dict[str, Any]]:
    """A synthetic session bag and its truth (TRUTH.yaml is gone afterwards)."""
    bag, truth = tmp / name, tmp / f'{name}_TRUTH.yaml'
    args = ['synth', '--seed', str(seed), '--out', str(bag), '--truth', str(truth)]
    for e in effects:
        args += ['--effect', e]
    assert cli.main([*args, '--protocol', protocol, '--torque-rate', '200', *extra]) == 0
    hidden: dict[str, Any] = load_yaml(truth.read_text())
    truth.unlink()  # the workflow never reads TRUTH.yaml: it is gone before the run
    return bag, hidden


JOBS_1 = bool(os.environ.get('PYTEST_XDIST_WORKER'))


def run(
    bags: Sequence[Path], out: Path, extra: Sequence[str] = ('--no-sensitivity',)
) -> dict[str, Any]:
    """``phrii-gap run`` on the bags, without figures (test/fileio checks them); the
    report with '_out' added."""
    measured = [a for b in bags for a in ('--measured', str(b))]
    # pytest-xdist already keeps both cores busy: one process per run (the pool is
    # run by the ambiguous case's first run), so no core runs two fits, no fit waits on IPC
    jobs = ['--jobs', '1'] if JOBS_1 and '--jobs' not in extra else []
    argv = ['run', *measured, '--out', str(out), '--no-plots', *jobs, *extra]
    assert cli.main(argv) == 0
    rep: dict[str, Any] = json.loads((out / 'report.json').read_text())
    rep['_out'] = str(out)
    return rep


def synth_and_run(
    tmp: Path, *args: Any, run_extra: Sequence[str] | None = None, **kw: Any
) -> dict[str, Any]:
    """:func:`synth` (same arguments), then :func:`run`, by default without the
    widened-prior refits; the report with '_hidden' (the truth) and '_bag' added."""
    bag, hidden = synth(tmp, *args, **kw)
    rep = run([bag], tmp / 'out', ('--no-sensitivity',) if run_extra is None else run_extra)
    rep['_hidden'] = hidden
    rep['_bag'] = str(bag)
    return rep


def contract_errors(report: Path | str) -> str:
    """The shared gap-report checker's output on a report.json ('' when it passes)."""
    from conftest import CONTRACTS

    checker = CONTRACTS / 'check_gap_report.py'
    out = subprocess.run(
        [sys.executable, str(checker), str(report)], capture_output=True, text=True, check=False
    )
    return '' if out.returncode == 0 and out.stdout.strip() == 'ok' else out.stdout + out.stderr


def named(rep: dict[str, Any]) -> list[str]:
    return [s['effect'] for s in rep['selected']]


#: PHRII_GAP_SLOW=1 also runs the tests marked ``gap_slow`` (more seeds of a case the
#: default run already covers; the mismatched suite itself is bench/gap_suite.py)
SLOW = os.environ.get('PHRII_GAP_SLOW') == '1'


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line('markers', 'gap_slow: more seeds of a covered case (PHRII_GAP_SLOW=1)')


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    if SLOW:
        return
    skip = pytest.mark.skip(reason='more seeds of a covered case: PHRII_GAP_SLOW=1 runs them')
    for item in items:
        if item.get_closest_marker('gap_slow'):
            item.add_marker(skip)
