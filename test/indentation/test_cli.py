"""The command line: a map that passes the contract, and clean failures that write nothing."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml
from conftest import CONTRACTS

from phrii_indentation import cli, synth

CHECKER = CONTRACTS / 'check_stiffness_map.py'


def check_contract(path: Path) -> None:
    out = subprocess.run(
        [sys.executable, str(CHECKER), str(path)], capture_output=True, text=True, check=False
    )
    assert out.stdout.strip() == 'ok', out.stdout
    assert out.returncode == 0


def test_map_and_plot(full_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, fig = tmp_path / 'map.yaml', tmp_path / 'map.png'
    assert cli.main([str(full_bag), '-o', str(out), '--plot', str(fig)]) == 0
    check_contract(out)
    assert fig.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    text = capsys.readouterr().out
    assert 'overall' in text and 'N/mm' in text and f'wrote {out}' in text
    doc = yaml.safe_load(out.read_text())
    assert doc['k_indenter_n_per_m'] == 2670.0
    assert len(doc['points']) == 15
    assert not [p for p in tmp_path.iterdir() if p.name.startswith('.')]  # no temp files left


def test_options_reach_the_analysis(full_bag: Path, tmp_path: Path) -> None:
    out = tmp_path / 'map.yaml'
    argv = [
        str(full_bag),
        '-o',
        str(out),
        '-q',
        '--k-indenter',
        '3000',
        '--fit-window',
        'depth',
        '--fit-depth-min',
        '0.0002',
        '--fit-depth-max',
        '0.0006',
        '--contact-method',
        'baseline',
        '--radial-direction',
        '0',
        '-1',
        '0',
    ]
    assert cli.main(argv) == 0
    doc = yaml.safe_load(out.read_text())
    assert doc['k_indenter_n_per_m'] == 3000.0
    assert doc['fit'] == {
        'window': 'depth',
        'range': [0.0002, 0.0006],
        'range_unit': 'm',
        'contact_method': 'baseline',
    }
    # Flipped radial direction: the two metacarpal lines swap names.
    first = doc['points'][0]
    assert first['region'] == 'metacarpal_3'
    check_contract(out)


def test_bad_option_value(
    full_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / 'map.yaml'
    assert cli.main([str(full_bag), '-o', str(out), '--point-radius', '5']) == 1
    err = capsys.readouterr().err
    assert err.startswith('phrii-indentation: error: point_radius must be in [0.0001, 0.1] m')
    assert not out.exists()


def test_bad_bag_exits_nonzero_and_keeps_the_old_map(
    bad_bag: tuple[Path, str, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, _, pattern = bad_bag
    old = tmp_path / 'old.yaml'
    old.write_text('earlier: map\n')
    new = tmp_path / 'new.yaml'
    assert cli.main([str(path), '-o', str(old)]) == 1
    assert cli.main([str(path), '-o', str(new), '--plot', str(tmp_path / 'f.png')]) == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2
    assert err[0].startswith('phrii-indentation: error: ')
    assert re.search(pattern, err[0])
    assert old.read_text() == 'earlier: map\n'
    assert not new.exists() and not (tmp_path / 'f.png').exists()
    assert {p.name for p in tmp_path.iterdir()} <= {'old.yaml', 'bad'}  # no temp files


def test_all_cycles_rejected_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = tmp_path / 'shallow'
    session = synth.simulate(
        synth.SynthConfig(
            seed=2,
            n_along=1,
            n_repetitions=2,
            lines=('metacarpal_2',),
            peak_force=0.5,
            force_window=(0.05, 0.3),
        )
    )
    synth.write_bag(session, bag)
    out = tmp_path / 'map.yaml'
    assert cli.main([str(bag), '-o', str(out)]) == 1
    err = capsys.readouterr().err
    assert 'every one of 2 cycles was rejected (peak force' in err
    assert not out.exists()


def test_command_in_a_child_process(bag_factory: Callable[..., Path], tmp_path: Path) -> None:
    # the entry point, on a session of 3 points (the analysis is test_map_and_plot's)
    bag = bag_factory('mcap', seed=5, n_along=1, n_repetitions=2, lines=('metacarpal_2',))
    out = tmp_path / 'map.yaml'
    env = dict(os.environ)
    r = subprocess.run(
        [sys.executable, '-m', 'phrii_indentation.cli', str(bag), '-o', str(out)],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    check_contract(out)
    r = subprocess.run(
        [
            sys.executable,
            '-m',
            'phrii_indentation.cli',
            str(tmp_path / 'nope'),
            '-o',
            str(tmp_path / 'x.yaml'),
        ],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    assert r.returncode == 1
    assert r.stderr.count('\n') == 1 and 'no such file or directory' in r.stderr


def test_synth_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 's'
    argv = [
        str(out),
        '--points-along',
        '1',
        '--repetitions',
        '1',
        '--lines',
        '1',
        '--storage',
        'sqlite3',
        '--wrench-rate',
        '500',
    ]
    assert synth.main(argv) == 0
    assert 'SYNTHETIC' in capsys.readouterr().out
    truth = yaml.safe_load(synth.truth_path(out).read_text())
    assert truth['synthetic'] is True and len(truth['points']) == 1
    assert synth.main(argv) == 1
    assert 'exists already, not overwriting' in capsys.readouterr().err
