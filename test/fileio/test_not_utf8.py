"""A YAML input that is not UTF-8 (random bytes) ends every tool with one line naming the
file, not a UnicodeDecodeError traceback."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from phrii_sim_node.cli import batch as batch_cli
from phrii_sim_node.cli import design as design_cli
from phrii_sim_node.cli import gap as gap_cli
from phrii_sim_node.cli import sim as sim_cli
from phrii_sim_node.core.errors import ConfigError
from phrii_sim_node.io.config import load_network
from phrii_sim_node.io.stiffness_map import load_stiffness_map
from phrii_sim_node.live import replay as replay_cli

REPO = Path(__file__).resolve().parents[2]
SESSION = str(REPO / 'bags' / 'session' / 'maestro_session')


@pytest.fixture
def binary(tmp_path: Path) -> Path:
    p = tmp_path / 'g.bin'
    data = np.random.default_rng(29).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    p.write_bytes(b'\xff' + data)  # never valid UTF-8, whatever the draw
    return p


def test_the_loaders_the_node_uses_name_the_file(binary: Path) -> None:
    # sim_node's model_config and dorsum_map parameters are read by these
    with pytest.raises(ConfigError, match=rf'Model config {binary} is not UTF-8 text'):
        load_network(binary)
    with pytest.raises(ConfigError, match=rf'{binary} is not UTF-8 text \(byte 0xff at offset 0'):
        load_stiffness_map(binary)


@pytest.mark.parametrize(
    ('tool', 'argv'),
    [
        (design_cli.main, ['{bin}', '-o', '{tmp}/d.yaml']),
        (sim_cli.main, ['sweep', '--config', '{bin}', '--out', '{tmp}/sw']),
        (gap_cli.main, ['run', '--measured', SESSION, '--model', '{bin}', '--out', '{tmp}/r']),
        (
            gap_cli.main,
            ['run', '--measured', SESSION, '--anatomy', '{bin}', '--out', '{tmp}/r'],
        ),
        (batch_cli.main, ['{bin}', '--out', '{tmp}/b']),
        (replay_cli.main, [SESSION, '--model', '{bin}', '-o', '{tmp}/est']),
        (replay_cli.main, [SESSION, '--dorsum-map', '{bin}', '-o', '{tmp}/est']),
    ],
)
def test_every_tool_names_the_file(
    tool: Callable[[list[str]], int],
    argv: list[str],
    binary: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    args = [a.format(bin=binary, tmp=tmp_path) for a in argv]
    assert tool(args) != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and 'Traceback' not in err, err
    assert re.search(rf'{binary} is not UTF-8 text', err), err
    assert not [p for p in tmp_path.iterdir() if p != binary]  # nothing written
