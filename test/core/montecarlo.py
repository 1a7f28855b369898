"""Monte Carlo draws of the uncertainty's sources, written apart from the propagation
code: each draw a model compiled at the drawn multipliers (on the base overrides)."""

from __future__ import annotations

import numpy as np
from phrii_sim_node.core import uncertainty as un
from phrii_sim_node.core.model import Model, compile_model


def drawn_models(
    model: Model, srcs: un.Sources, n: int, seed: int
) -> tuple[list[Model], np.ndarray]:
    """``n`` seeded draws of every source: the compiled models and the drawn values
    z (n, n_sources) in each source's units (an input source's offset)."""
    rng = np.random.default_rng(seed)
    sig = np.array([s.sigma for s in srcs.sources])
    z = rng.standard_normal((n, len(sig))) * sig
    models = []
    for row in z:
        ov = dict(srcs.base_overrides)
        for s, zj in zip(srcs.sources, row, strict=True):
            if s.overrides is not None:
                for k, v in s.overrides(float(zj)).items():
                    ov[k] = ov.get(k, 1.0) * v
        models.append(compile_model(model.network, ov))
    return models, z
