"""docs/tutorial.md runs as written: each ``bash`` block, in order, in one shell, in a
folder of its own (the bundled bags, config and venv linked in read-only). A block that
fails, an output excerpt (the ``text`` block after a command block) the commands did not
print, or a ``$OUT/...`` file the page names that the run did not write, fails the test
with the block's own output."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
TUTORIAL = REPO / 'docs' / 'tutorial.md'
LINKED = ('bags', 'config', 'scripts', '.venv')
MARK = '@@phrii-tutorial-block'
FENCE = re.compile(r'^```(\w*)\n(.*?)^```\n', re.S | re.M)


@dataclass
class Block:
    line: int  # where the block starts in the page
    code: str
    expect: list[str]  # lines its output must contain ('...' at the end: a prefix)


def blocks(text: str) -> list[Block]:
    """The page's bash blocks, each with the text block right after it, if any."""
    out: list[Block] = []
    last_end = -1
    for m in FENCE.finditer(text):
        lang, body = m.group(1), m.group(2)
        if lang == 'bash':
            out.append(Block(text.count('\n', 0, m.start()) + 1, body, []))
        elif lang == 'text' and out and text[last_end : m.start()].strip() == '':
            out[-1].expect = [ln for ln in body.splitlines() if ln.strip()]
        last_end = m.end()
    return out


def run(text: str, work: Path, env: dict[str, str], timeout: float = 300) -> Path:
    """Run the page's bash blocks in ``work``; return the folder ``$OUT`` named.
    AssertionError naming the block that failed or printed something else."""
    for name in LINKED:
        (work / name).symlink_to(REPO / name)
    bs = blocks(text)
    script = ['set -euo pipefail']
    for i, b in enumerate(bs):
        script += [f'echo "{MARK} {i}"', b.code]
    script.append(f'echo "{MARK} end ${{OUT:-}}"')
    proc = subprocess.Popen(
        ['bash', '-c', '\n'.join(script)],
        cwd=work,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,  # a node the page starts is stopped with the shell
    )
    try:
        output, _ = proc.communicate(timeout=timeout)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    parts = re.split(rf'^{MARK} (\S+)(?: (.*))?\n', output, flags=re.M)
    # parts: [before, id0, extra0, out0, id1, extra1, out1, ...]
    got = {parts[i]: (parts[i + 1], parts[i + 2]) for i in range(1, len(parts) - 2, 3)}
    for i, b in enumerate(bs):
        where = f'docs/tutorial.md block at line {b.line}'
        if str(i) not in got:
            break
        out = got[str(i)][1]
        if str(i + 1) not in got and 'end' not in got:
            raise AssertionError(f'{where} failed (exit {proc.returncode}):\n{b.code}\n{out}')
        for want in b.expect:
            if want.endswith('...'):
                ok = any(ln.startswith(want[:-3]) for ln in out.splitlines())
            else:
                ok = want in out.splitlines()
            assert ok, f'{where} did not print {want!r}; it printed:\n{out}'
    assert 'end' in got and proc.returncode == 0, f'exit {proc.returncode}:\n{output[-3000:]}'
    return work / got['end'][0]


def test_the_tutorial_runs_as_written(tmp_path: Path, ros_env: dict[str, str]) -> None:
    text = TUTORIAL.read_text()
    assert len(blocks(text)) >= 6
    out = run(text, tmp_path, ros_env)
    assert out != tmp_path and out.is_dir()
    named = sorted(set(re.findall(r'\$OUT/([\w.-]+(?:/[\w.-]+)*)', text)))
    assert 'dorsum_map.yaml' in named and 'gap/report.md' in named
    missing = [n for n in named if not (out / n).exists()]
    assert not missing, f'docs/tutorial.md names files the run did not write: {missing}'
    assert not [p for p in (tmp_path / 'out').rglob('*') if p.name.startswith('.')]


def test_a_rotted_page_fails_naming_its_block(tmp_path: Path, ros_env: dict[str, str]) -> None:
    page = (
        'Intro.\n\n```bash\nOUT=here\nmkdir -p "$OUT"\necho made\n```\n\n```text\nmade\n```\n\n'
        'Then:\n\n```bash\nbash scripts/renamed.sh --option\n```\n'
    )
    (tmp_path / 'a').mkdir()
    with pytest.raises(AssertionError, match=r'(?s)block at line 15 failed.*renamed.sh'):
        run(page, tmp_path / 'a', ros_env)
    wrong = page.replace('```text\nmade', '```text\nmade it')
    (tmp_path / 'b').mkdir()
    with pytest.raises(AssertionError, match=r"line 3 did not print 'made it'"):
        run(wrong, tmp_path / 'b', ros_env)
