"""phrii-replay meets the faults of real sessions, as real processes: a full disk (a real
256 KiB tmpfs) stops it at once naming the file and leaves nothing behind; a replay
killed outright (SIGKILL) leaves a recording that ``phrii-replay recover`` makes into a
bag rosbags opens, its node ends with it, and the next replay names the folder."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import alive, children

BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parents[2]
SESSION = REPO / 'bags' / 'session' / 'maestro_session'  # bundled, read-only
#: PHRII_FAULTS_SLOW=1 also runs the killed replay (about 14 s: two replays and a recovery)
SLOW = os.environ.get('PHRII_FAULTS_SLOW') == '1'


@pytest.fixture
def full_disk(tmp_path: Path) -> Iterator[Path]:
    d = tmp_path / 'full'
    d.mkdir()
    got = subprocess.run(
        ['mount', '-t', 'tmpfs', '-o', 'size=256k', 'tmpfs', str(d)],
        capture_output=True,
        text=True,
        check=False,
    )
    if got.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here (needs root): {got.stderr.strip()}')
    try:
        yield d
    finally:
        subprocess.run(['umount', '-l', str(d)], check=False)


def test_a_full_disk_stops_the_replay_naming_the_file(
    full_disk: Path, ros_env: dict[str, str]
) -> None:
    argv = [str(BIN / 'phrii-replay'), str(SESSION), '-o', str(full_disk / 'est')]
    got = subprocess.run(
        [*argv, '--duration', '3'], env=ros_env, capture_output=True, text=True, timeout=120
    )
    assert got.returncode == 1, got.stderr
    err = got.stderr.strip().splitlines()
    assert len(err) == 1 and 'Traceback' not in got.stderr, got.stderr
    assert err[0].startswith(f'phrii-replay: could not write the recording {full_disk}/.est.rec-')
    assert 'No space left on device; the incomplete recording' in err[0]
    assert err[0].endswith('was removed')
    assert list(full_disk.iterdir()) == []  # the disk is as full as before: nothing kept


@pytest.mark.skipif(not SLOW, reason='a killed replay and its recovery: PHRII_FAULTS_SLOW=1')
def test_a_killed_replay_leaves_a_recoverable_recording(
    tmp_path: Path, ros_env: dict[str, str]
) -> None:
    from rosbags.rosbag2 import Reader

    out = tmp_path / 'est'
    argv = [str(BIN / 'phrii-replay'), str(SESSION), '-o', str(out), '--duration', '3']
    p = subprocess.Popen(argv, env=ros_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    kids: list[int] = []
    # recording under way: chunks are on disk (the 64 KiB or 0.5 s flush), more to come
    while p.poll() is None and time.monotonic() < deadline:
        kids = children(p.pid) or kids
        files = list(tmp_path.glob('.est.rec-*/bag/*.mcap'))
        if files and files[0].stat().st_size > 20_000:
            break
        time.sleep(0.05)
    p.kill()
    p.wait()
    p.stderr.close()  # type: ignore[union-attr]
    assert kids, 'the replay never started its node'
    stop = time.monotonic() + 10
    while any(alive(k) for k in kids) and time.monotonic() < stop:
        time.sleep(0.05)
    assert not [k for k in kids if alive(k)], 'sim_node outlived the killed replay'
    (left,) = tmp_path.glob('.est.rec-*')

    # the next replay into the same output names it (and here stops at a bad option)
    nxt = subprocess.run(
        [*argv[:-1], '-1'], env=ros_env, capture_output=True, text=True, timeout=60
    )
    assert nxt.returncode == 1
    assert f'an interrupted recording is kept in {left}: phrii-replay recover {left}' in nxt.stdout

    rec = subprocess.run(
        [str(BIN / 'phrii-replay'), 'recover', str(left)],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert rec.returncode == 0, rec.stderr
    assert rec.stdout.startswith(f'phrii-replay recover: wrote {out} (')
    with Reader(out) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        assert counts['/phrii/relative_displacement'] > 0
        assert counts['/phrii/pressure_map'] > 0
        stamps = [t for _, t, _ in r.messages()]
    assert len(stamps) == sum(counts.values())  # every message reads back
    assert sorted(q.name for q in tmp_path.iterdir()) == ['est']  # the hidden folder is gone
