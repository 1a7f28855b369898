"""YAML reading and atomic writing shared by every phrii tool."""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from ..core.errors import ConfigError


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads 1e5 / 2.5e-3 as floats (YAML 1.2 style)."""


_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(
        r'^[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?$|^[-+]?\.(?:inf|Inf|INF)$|^\.(?:nan|NaN|NAN)$'
    ),
    list('-+0123456789.'),
)


def _construct_float(loader: yaml.SafeLoader, node: yaml.Node) -> Any:
    text = loader.construct_scalar(node)  # type: ignore[arg-type]
    if re.fullmatch(r'[-+]?\d+', str(text)):
        return int(text)
    return loader.construct_yaml_float(node)  # type: ignore[arg-type]


_Loader.add_constructor('tag:yaml.org,2002:float', _construct_float)


def load_yaml(text: str) -> Any:
    return yaml.load(text, Loader=_Loader)


def read_yaml(path: str | Path, what: str, error: type[ValueError] = ConfigError) -> Any:
    """The YAML document in ``path``; an unreadable file or bad YAML raises ``error`` with
    one line naming ``what`` it is (``'Model config'``: "Could not read model config P:
    ...", "Model config P is not valid YAML: ...")."""
    p = Path(path)
    try:
        text = p.read_text(encoding='utf-8')
    except OSError as err:
        msg = f'Could not read {what.lower()} {p}: {err.strerror or err}'
        raise error(msg) from err
    except UnicodeDecodeError as err:
        msg = (
            f'{what} {p} is not UTF-8 text (byte 0x{err.object[err.start]:02x} at offset '
            f'{err.start}): YAML files are read as UTF-8'
        )
        raise error(msg) from err
    try:
        return load_yaml(text)
    except Exception as err:  # yaml.YAMLError and its scanner errors
        msg = f'{what} {p} is not valid YAML: ' + ' '.join(str(err).split())
        raise error(msg) from err


def write_atomic(path: str | Path, write: Callable[[Path], object]) -> None:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then move it over ``path``
    with the user's normal file mode: a reader never sees a half-written file, and on any
    error the file that was there before is left as it was. The one atomic writer of the
    project's outputs (YAML, JSON, CSV, figures, maps). An OSError is raised naming
    ``path``, never the hidden temporary file."""
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f'.{p.name}.', suffix=p.suffix, dir=p.parent)
    except OSError as err:
        raise OSError(err.errno, err.strerror, str(p)) from err
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        with tmp.open('rb+') as f:
            os.fsync(f.fileno())
        user_mode(tmp)
        os.replace(tmp, p)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text_atomic(path: str | Path, text: str) -> None:
    """:func:`write_atomic` of a text."""
    write_atomic(path, lambda tmp: tmp.write_text(text))


def user_mode(path: str | Path) -> None:
    """Give ``path`` the mode a plain open() or mkdir() would (mkstemp and mkdtemp make
    it private, and an output renamed into place would keep that)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, (0o777 if Path(path).is_dir() else 0o666) & ~umask)


def check_output_dir(out: str | Path) -> None:
    """Before any long work: ``out`` must not exist yet and its folder must exist and take
    new files (tried, not guessed from permission bits). Raises ConfigError naming why."""
    p = Path(out)
    if p.exists():
        msg = f'output {p} already exists; not overwriting'
        raise ConfigError(msg)
    parent = p.parent
    if not parent.is_dir():
        what = 'is not a folder' if parent.exists() else 'does not exist'
        msg = f'output folder {parent} {what}'
        raise ConfigError(msg)
    _try_writing(parent)


def check_writable_dir(folder: str | Path) -> None:
    """Before any long work: ``folder`` (existing or to be made) can take new files."""
    p = Path(folder)
    base = next(d for d in (p, *p.parents) if d.exists() or d == Path(d.anchor or '.'))
    if not base.is_dir():
        msg = f'output folder {p}: {base} is not a folder'
        raise ConfigError(msg)
    _try_writing(base)


def _try_writing(folder: Path) -> None:
    try:
        Path(tempfile.mkdtemp(prefix='.phrii-check.', dir=folder)).rmdir()
    except OSError as err:
        msg = f'cannot write in output folder {folder}: {err.strerror or err}'
        raise ConfigError(msg) from err


def dump_yaml(doc: Any) -> str:
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100)


def unshared(v: Any) -> Any:
    """A copy of a loaded document in which no two places share an object (YAML merge
    keys share the values of ``<<: *anchor``; a deepcopy keeps them shared, so an edit in
    place would land twice)."""
    if isinstance(v, dict):
        return {k: unshared(x) for k, x in v.items()}
    if isinstance(v, list):
        return [unshared(x) for x in v]
    return v
