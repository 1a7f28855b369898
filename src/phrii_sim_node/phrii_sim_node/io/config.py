"""Where phrii's shipped configuration lives, and reading a model network from a file.

The one config locator: a path given by the user, else the installed share/
(``share/phrii_sim_node/config``, through the ament index when it is there), else the
source tree's ``config/``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from ..core.anatomy import Anatomy, parse_anatomy
from ..core.errors import ConfigError
from ..core.network import Network, parse_network
from .yamlio import read_yaml

T = TypeVar('T')
PACKAGE = 'phrii_sim_node'
SOURCE_CONFIG = Path(__file__).resolve().parents[4] / 'config'


def config_dirs() -> list[Path]:
    """Directories searched for shipped config files, in order."""
    dirs = []
    try:
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory(PACKAGE)) / 'config')
    except Exception:  # not installed, or no ament index: fall through
        pass
    dirs += [Path(sys.prefix) / 'share' / PACKAGE / 'config', SOURCE_CONFIG]
    return dirs


def find_config(name: str | Path = '', what: str = 'model config') -> Path:
    """A config file: ``name`` itself when it is a file, else a shipped file of that name
    (``.yaml`` optional); '' is the shipped Maestro network."""
    p = Path(name)
    if str(name) and p.is_file():
        return p
    stem = str(name) or 'maestro_index'
    fname = stem if stem.endswith('.yaml') else f'{stem}.yaml'
    for d in config_dirs():
        if (d / fname).is_file():
            return d / fname
    shipped = sorted({p.stem for d in config_dirs() if d.is_dir() for p in d.glob('*.yaml')})
    msg = f'{what} {str(name)!r} not found (a path, or a shipped name: {", ".join(shipped)})'
    raise ConfigError(msg)


def default_model_config() -> Path:
    """The shipped Maestro network."""
    return find_config('maestro_index.yaml')


def _load(path: str | Path, what: str, prefix: str, parse: Callable[[Any], T]) -> T:
    """A YAML file read and validated by ``parse``; its errors name the file."""
    p = Path(path)
    doc = read_yaml(p, what)
    try:
        return parse(doc)
    except ConfigError as err:
        msg = f'{prefix}{p}: {err}'
        raise ConfigError(msg) from err


def load_network(path: str | Path) -> Network:
    """Read and validate a network YAML file (see config/maestro_index.yaml)."""
    return _load(path, 'Model config', '', parse_network)


def load_anatomy(path: str | Path) -> Anatomy:
    """Read and validate a subject's measured anatomy (see :mod:`..core.anatomy`)."""
    return _load(path, 'Anatomy file', 'anatomy file ', parse_anatomy)
