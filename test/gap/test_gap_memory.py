"""Memory in the holds (gap/memory.py): the creep and path statistics against exact values
on hand-made points, and relaxation named from its creep on a truth of another contact
law (the Winkler foundation, written without the core's element code)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from phrii_sim_node.gap.data import Points
from phrii_sim_node.gap.memory import CREEP_Z, creep_z, diagnose, statements, visits

from .conftest import contract_errors, named, synth_and_run

SINCE = (0.05, 0.17, 0.68)  # the hold windows' times after their step [s]
SIGMA = 0.001


def points(
    levels: list[float], creep: float = 0.0, offset: dict[int, float] | None = None
) -> Points:
    """Holds of 1 s at moment ``levels`` [N m] (pretension 5 N), three windows each; the
    rotation is 0.2 rad per N m, plus ``creep`` [rad] times the step's sign between the
    first and the last window (linear in time from 0.1 s), plus ``offset`` [rad] on the
    holds numbered in it."""
    t, y, m, since = [], [], [], []
    for h, lv in enumerate(levels):
        sign = 0.0 if h == 0 else math.copysign(1.0, lv - levels[h - 1])
        for s in SINCE:
            t.append(h + s)
            grow = max(0.0, (s - SINCE[1]) / (SINCE[-1] - SINCE[1]))
            y.append([0.2 * lv + sign * creep * grow + (offset or {}).get(h, 0.0), 0.0, 0.0])
            m.append(lv)
            since.append(s)
    n = len(t)
    return Points(
        name='hand-made',
        t=np.array(t),
        y=np.array(y),
        sigma=np.full((n, 3), SIGMA),
        torque=np.array(m),
        pretension=np.full(n, 5.0),
        since_step=np.array(since),
        rate=np.zeros(n),
        kind=('hold',) * n,
        events=np.arange(1.0, len(levels)),
        ramps=np.zeros((0, 2)),
        time_offset=0.0,
        noise_raw=np.full(3, SIGMA),
    )


LEVELS = [0.0, 0.25, 0.0, 0.5, 0.0, -0.25, 0.0]


def test_creep_z_is_the_signed_creep_over_its_noise() -> None:
    p = points(LEVELS, creep=3 * SIGMA)
    assert [len(v) for v in visits(p)] == [3] * len(LEVELS)
    still = points(LEVELS)
    z, holds = creep_z([p], [still.y])  # the model: the same static response, no creep
    # six holds with a step; each creeps by 3 sigma of one window from its window at
    # 0.17 s (the first from CREEP_FROM_S on) to its last: 3 / sqrt(2) per hold
    n = len(LEVELS) - 1
    assert holds[0] == n and holds[1] == 0  # no step beyond the noise in x or y
    assert z[0] == pytest.approx(math.sqrt(n) * 3 / math.sqrt(2), rel=1e-12)
    assert z[1] == 0.0 and z[2] == 0.0
    # creep the model makes too is no memory beyond it; creep against the step is negative
    assert creep_z([p], [p.y])[0][0] == pytest.approx(0.0, abs=1e-9)
    back = points(LEVELS, creep=-3 * SIGMA)
    assert creep_z([back], [still.y])[0][0] == pytest.approx(-z[0], rel=1e-12)
    assert z[0] >= CREEP_Z > creep_z([points(LEVELS, creep=SIGMA)], [still.y])[0][0]


def test_relaxation_is_fitted_only_where_the_holds_creep() -> None:
    """Relaxation's fit is skipped (scored at 'off') when no channel's creep beyond the
    model reaches SCREEN_Z; fitted when one does, or when no hold has a step to tell."""
    from types import SimpleNamespace
    from typing import Any

    from phrii_sim_node.gap.workflow import SCREEN_Z, no_creep

    def why(p: Points, pred: Points) -> str | None:
        s: Any = SimpleNamespace(points=p)
        f: Any = SimpleNamespace(pred=[pred.y])
        return no_creep([s], f)

    still = points(LEVELS)
    assert SCREEN_Z == 2.0
    # six holds, each creeping c from its window at 0.17 s to its last: z = sqrt(6) c / sqrt(2)
    assert why(points(LEVELS, creep=1.2 * SIGMA), still) is None  # z 2.08
    weak = why(points(LEVELS, creep=1.1 * SIGMA), still)  # z 1.91
    assert weak is not None and 'largest z 1.9 < 2 over 6 holds' in weak
    said = why(still, still)
    assert said is not None and said.startswith('not fitted') and 'largest z 0.0' in said
    # creep against the step's direction is no relaxation
    assert why(points(LEVELS, creep=-3 * SIGMA), still) is not None
    flat = points([0.0] * 4)  # holds without a step: the test cannot tell
    assert why(flat, flat) is None


def test_path_memory_is_the_spread_of_holds_at_one_load() -> None:
    # the four holds at 0 N m: the second and third sit 2 mrad off (slip left an offset)
    p = points(LEVELS, offset={2: 0.002, 4: 0.002})
    model = points(LEVELS)
    by = {(m.kind, m.channel): m for m in diagnose([p], [model.y])}
    path = by[('path', 'rotation')]
    assert path.n == 3  # four holds at one load: three degrees of freedom
    # about their mean (1 mrad): four deviations of 1 mrad, each 1 sigma
    assert path.chi2_measured == pytest.approx(4.0, rel=1e-9)
    assert path.chi2_model == pytest.approx(0.0, abs=1e-12)
    assert path.chi2_residual == pytest.approx(4.0, rel=1e-9)
    assert path.size_measured == pytest.approx(0.001, rel=1e-9)
    assert by[('creep', 'rotation')].chi2_measured == pytest.approx(0.0, abs=1e-12)
    # 4 on 3 degrees of freedom is noise; 20 mrad off is memory, the model's or the recording's
    assert statements([m.as_dict() for m in diagnose([p], [model.y])])[0].startswith('No memory')
    far = points(LEVELS, offset={2: 0.02, 4: 0.02})
    says = statements([m.as_dict() for m in diagnose([model], [far.y])])
    assert any('the model slips or relaxes where the subject does not' in s for s in says)
    says = statements([m.as_dict() for m in diagnose([far], [model.y])])
    assert any('slip or relaxation is missing' in s for s in says)
    quiet = statements([m.as_dict() for m in diagnose([model], [model.y])])
    assert quiet == [
        'No memory beyond the noise in the holds: the misfit is in the static response.'
    ]


def test_relaxation_named_from_its_creep_on_another_contact_law(tmp_path: Path) -> None:
    """Relaxation hidden on a Winkler truth of another hand: every candidate only absorbs
    part of a misfit that is mostly static (the contact law), so the rule ends at a
    model-form error; the recording creeps in the step's direction during holds, which
    of the catalogue only relaxation does, and relaxation fitted to the holds explains it.
    Fails where relaxation is named only by the rule (the rule ends at a model-form error)."""
    extra = ['--engine', 'winkler', '--subject', '12654']
    rep = synth_and_run(tmp_path, ['viscoelastic_relaxation'], 12654, extra, 'tiny')
    assert not any(c['qualifies'] for c in rep['candidates'])  # the rule alone: none
    assert named(rep) == ['viscoelastic_relaxation'], rep['memory']
    # the holds creep, so the rule's round fitted relaxation too
    assert next(c for c in rep['candidates'] if c['effect'] == 'viscoelastic_relaxation')['fitted']
    sel = rep['selected'][0]
    mem = rep['memory']
    assert sel['named_by'] == 'creep' and mem['named_from_creep']
    assert max(mem['creep_z']) >= CREEP_Z and max(map(abs, mem['creep_z_after'])) < CREEP_Z
    # the core's Maxwell branch standing in for the foundation's own relaxation: its time
    # constant in the creep fit's interval and near the truth's (0.53 s against 0.45 s),
    # its stiffness ratio not (0.78 against 1.66: the two relax differently)
    tau = rep['_hidden']['effects']['viscoelastic_relaxation']['tau_s']
    lo, hi = sel['ci95']['tau_s']
    assert lo < tau < hi and tau / 1.5 < sel['params']['tau_s'] < 1.5 * tau
    assert rep['after']['heldout_rmse'] < rep['baseline']['heldout_rmse']
    assert (tmp_path / 'out' / 'augmented_model.yaml').exists()
    report = (tmp_path / 'out' / 'report.md').read_text()
    assert 'named from its creep' in report and '## Memory' in report
    assert contract_errors(tmp_path / 'out' / 'report.json') == ''
