"""A tool's output folder appears whole or not at all: a folder used twice holds only the
second run's files, a folder holding files the tool does not write is refused before the
work, and a hidden folder left by a killed run is removed by the next one."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from phrii_sim_node.cli import gap as gap_cli
from phrii_sim_node.cli import sim as sim_cli

PROTOCOL = """segments:
  - {kind: step, torque: 0.0, duration: 0.6, pretension: 5.0}
  - {kind: step, torque: 0.4, duration: 0.8, pretension: 5.0}
  - {kind: step, torque: 0.0, duration: 0.6, pretension: 5.0}
  - {kind: step, torque: 0.2, duration: 0.8, pretension: 5.0}
"""


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, '-c', 'pass'])
    p.wait()
    return p.pid


def test_a_reused_gap_folder_keeps_nothing_of_the_earlier_run(tmp_path: Path) -> None:
    (tmp_path / 'mini.yaml').write_text(PROTOCOL)
    bag = tmp_path / 'bag'
    argv = ['synth', '--effect', 'none', '--seed', '2', '--out', str(bag), '--truth']
    argv += [str(tmp_path / 'T.yaml'), '--protocol', str(tmp_path / 'mini.yaml')]
    assert gap_cli.main([*argv, '--torque-rate', '200']) == 0
    out = tmp_path / 'gap'
    out.mkdir()
    # an earlier run that named an effect, and one that was killed while it wrote
    (out / 'augmented_model.yaml').write_text('# named by an earlier run\n')
    (out / 'report.json').write_text('{}\n')
    killed = tmp_path / f'.gap.new-{_dead_pid()}-abcd'
    killed.mkdir()
    (killed / 'report.md').write_text('half\n')
    run = ['run', '--measured', str(bag), '--out', str(out), '--jobs', '1', '--no-sensitivity']
    assert gap_cli.main(run) == 0
    rep = json.loads((out / 'report.json').read_text())
    assert rep['selected'] == []
    assert not (out / 'augmented_model.yaml').exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['T.yaml', 'bag', 'gap', 'mini.yaml']
    # the figures (the gap tests elsewhere run with --no-plots), each linked from report.md
    figures = ['gap_conditions.png', 'gap_fit.png', 'gap_residuals.png']
    assert sorted(p.name for p in out.glob('*.png')) == figures
    assert all((out / f).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' for f in figures)
    md = (out / 'report.md').read_text()
    assert all(f'![{f}]({f})' in md for f in figures)
    # --no-plots: none, and none linked
    assert gap_cli.main([*run, '--no-plots']) == 0
    assert not list(out.glob('*.png')) and '.png' not in (out / 'report.md').read_text()


def test_a_folder_with_other_files_is_refused_before_the_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / 'results'
    out.mkdir()
    (out / 'notes.txt').write_text('mine\n')
    (out / 'sweep.csv').write_text('earlier\n')
    assert sim_cli.main(['sweep', '--out', str(out), '--moments', '0.1']) == 1
    err = capsys.readouterr().err.strip()
    assert re.fullmatch(
        rf'phrii-sim: output folder {out} holds files phrii-sim sweep does not write '
        r'\(notes.txt\); it would be replaced whole: give a new or empty folder',
        err,
    ), err
    assert sorted(p.name for p in out.iterdir()) == ['notes.txt', 'sweep.csv']
    assert (out / 'sweep.csv').read_text() == 'earlier\n'
    # an earlier output of the same tool is replaced whole
    (out / 'notes.txt').unlink()
    assert sim_cli.main(['sweep', '--out', str(out), '--moments', '0.1']) == 0
    assert sorted(p.name for p in out.iterdir()) == ['sweep.csv', 'sweep.png']
    assert (out / 'sweep.csv').read_text().startswith('pretension_n,')
    assert [p.name for p in tmp_path.iterdir()] == ['results']
