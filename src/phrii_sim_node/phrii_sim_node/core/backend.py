"""Which implementation evaluates a compiled model: the numpy reference
(:func:`phrii_sim_node.core.model.evaluate` and the solvers' Python Newton) or the
compiled C kernel (``_kernel.c``, :mod:`.kernel`). Chosen once per model by
:func:`phrii_sim_node.core.model.compile_model`; the solvers follow ``model.backend``.
"""

from __future__ import annotations

from enum import Enum
from typing import Any

#: the kernel's array layout version (as in _kernel.c); a build of another layout is ignored
LAYOUT_VERSION = 9
#: the kernel's fixed buffer for the nodes of one moment load
MAX_MOMENT_NODES = 64

_kernel: Any
try:
    from . import _kernel  # type: ignore[attr-defined,no-redef]
except ImportError:  # not built (running from the source tree): the reference serves
    _kernel = None
if _kernel is not None and getattr(_kernel, 'LAYOUT_VERSION', None) != LAYOUT_VERSION:
    _kernel = None  # a stale build of an older layout: never call it


class Backend(Enum):
    REFERENCE = 'reference'  # numpy, every network (2D and 3D, static and dynamic)
    COMPILED = 'compiled'  # the C kernel: 2D and 3D; steady state, implicit and explicit steps


def compiled_available() -> bool:
    return _kernel is not None


def compiled_module() -> Any:
    """The C extension (None when not built)."""
    return _kernel


def compiled_reason(dim: int, moment_nodes: list[int]) -> str | None:
    """Why the compiled backend cannot serve a network, or None when it can."""
    if _kernel is None:
        return 'the compiled kernel is not built (running from the source tree)'
    if dim not in (2, 3):
        return f'the compiled kernel covers 2D and 3D networks, this one is {dim}D'
    if any(n > MAX_MOMENT_NODES for n in moment_nodes):
        return f'an attachment under a moment has more than {MAX_MOMENT_NODES} nodes'
    return None


def choose(requested: str | Backend, dim: int, moment_nodes: list[int]) -> Backend:
    """``'auto'``: the compiled kernel where it applies, else the reference; a named
    backend that cannot serve the network raises ValueError saying why."""
    if requested == 'auto':
        return Backend.REFERENCE if compiled_reason(dim, moment_nodes) else Backend.COMPILED
    try:
        b = Backend(requested)
    except ValueError:
        msg = f'unknown backend {requested!r} (auto, reference, compiled)'
        raise ValueError(msg) from None
    why = compiled_reason(dim, moment_nodes) if b is Backend.COMPILED else None
    if why:
        msg = f'backend "compiled" cannot serve this network: {why}'
        raise ValueError(msg)
    return b
