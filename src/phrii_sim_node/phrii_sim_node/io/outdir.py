"""Output folders that appear whole or not at all.

A tool writes into a hidden sibling folder (``.NAME.new-PID-XXXX``) and swaps it in when
everything is written: a reader never sees a half-written run, an interrupted or failed
run leaves the earlier folder as it was, and a folder used twice holds only the second
run's files (none of the first run's left beside them). The swap is one
``renameat2(RENAME_EXCHANGE)`` where the file system has it (else two renames). A
sibling left by a process that no longer runs (killed by SIGKILL or a power loss) is
removed by the next run into the same folder.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fnmatch
import glob
import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

from ..core.errors import ConfigError
from .yamlio import check_writable_dir, user_mode

_AT_FDCWD = -100
_RENAME_EXCHANGE = 2


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step; False where the system cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    rc = fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def stale_folders(parent: Path, prefix: str) -> list[Path]:
    """Entries ``PREFIXPID-*`` of ``parent`` whose process (PID) no longer runs."""
    found = []
    with contextlib.suppress(OSError):
        for p in Path(parent).glob(f'{glob.escape(prefix)}*-*'):
            pid = p.name[len(prefix) :].split('-', 1)[0]
            if pid.isdigit() and not _alive(int(pid)):
                found.append(p)
    return sorted(found)


def stale_siblings(out: Path, kind: str = 'new') -> list[Path]:
    """Hidden ``.NAME.KIND-PID-*`` siblings of ``out`` whose process no longer runs."""
    out = Path(os.path.abspath(out))
    return stale_folders(out.parent, f'.{out.name}.{kind}-')


def sibling(out: Path, kind: str = 'new') -> Path:
    """A new hidden folder beside ``out``, named for this process (see :func:`stale_siblings`)."""
    out = Path(os.path.abspath(out))
    return Path(tempfile.mkdtemp(prefix=f'.{out.name}.{kind}-{os.getpid()}-', dir=out.parent))


def check_replaceable(out: str | Path, owns: Sequence[str], tool: str) -> None:
    """Before any long work: ``out`` is new, empty, or an earlier output of ``tool``
    (every entry matches one of the ``owns`` patterns), and its parent takes new files.
    Raises ConfigError naming why not."""
    p = Path(os.path.abspath(out))
    if p.exists() and not p.is_dir():
        msg = f'output {out} exists and is not a folder'
        raise ConfigError(msg)
    if p.is_dir():
        foreign = sorted(
            e.name for e in p.iterdir() if not any(fnmatch.fnmatch(e.name, o) for o in owns)
        )
        if foreign:
            more = f' and {len(foreign) - 3} more' if len(foreign) > 3 else ''
            msg = (
                f'output folder {out} holds files {tool} does not write '
                f'({", ".join(foreign[:3])}{more}); it would be replaced whole: give a new '
                'or empty folder'
            )
            raise ConfigError(msg)
    if p.parent == p:
        msg = f'output folder {out}: cannot replace the root folder'
        raise ConfigError(msg)
    check_writable_dir(p.parent)


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        p.unlink(missing_ok=True)


@contextlib.contextmanager
def output_folder(out: str | Path, owns: Sequence[str], tool: str) -> Iterator[Path]:
    """A folder to write a run's outputs into; swapped in for ``out`` when the block ends
    without an error, removed otherwise (see the module docstring). ``owns``: the name
    patterns of ``tool``'s outputs (:func:`check_replaceable`)."""
    p = Path(os.path.abspath(out))
    check_replaceable(p, owns, tool)
    p.parent.mkdir(parents=True, exist_ok=True)
    for old in stale_siblings(p):
        _remove(old)
    tmp = sibling(p)
    try:
        yield tmp
        user_mode(tmp)
        if p.is_dir():
            check_replaceable(p, owns, tool)  # again: files may have come meanwhile
            if not _exchange(tmp, p):
                old = sibling(p, 'old')
                os.replace(p, old / p.name)
                os.replace(tmp, p)
                os.replace(old / p.name, tmp)
                old.rmdir()
        else:
            os.replace(tmp, p)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def files_together(paths: Sequence[Path]) -> Iterator[list[Path]]:
    """Hidden temporary names beside each of ``paths`` (same suffix) to write the files
    of one run; moved over ``paths`` in the given order when the block ends without an
    error, removed otherwise: files made together are not left mixed with an earlier
    run's when one of them fails."""
    staged = []
    for p in paths:
        p = Path(os.path.abspath(p))
        for old in stale_siblings(p):
            _remove(old)
        fd, name = tempfile.mkstemp(
            prefix=f'.{p.name}.new-{os.getpid()}-', suffix=p.suffix, dir=p.parent
        )
        os.close(fd)
        os.unlink(name)  # the writer makes it (its own atomic write)
        staged.append(Path(name))
    try:
        yield staged
        for tmp, p in zip(staged, paths, strict=True):
            os.replace(tmp, p)
    finally:
        for tmp in staged:
            _remove(tmp)
