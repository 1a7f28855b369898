"""Reports of the gap workflow: report.json (the contract of
``shared/contracts/check_gap_report.py``), report.md with figures, and the augmented
model config (a complete network YAML the live node loads)."""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.anatomy import write_geometry
from ..core.network import Network
from ..io.yamlio import dump_yaml, load_yaml, unshared, write_atomic, write_text_atomic
from . import catalogue
from .fit import Fit, Session, param_report
from .memory import diagnose, statements
from .runner import CHANNELS
from .workflow import Result, by_condition, disagreement

FloatArray = NDArray[np.float64]

UNITS = {'rotation_rad': 'rad', 'x_m': 'm', 'y_m': 'm'}


def gap_of(rmse: float) -> float:
    """The part of a held-out error (noise units) that the noise does not explain."""
    return math.sqrt(max(rmse * rmse - 1.0, 0.0))


def _physical_rmse(f: Fit, sessions: list[Session], heldout: bool) -> dict[str, float]:
    z = (f.cv_z if heldout else f.z).reshape(-1, 3)
    sig = np.concatenate([s.points.sigma for s in sessions])
    e = z * sig
    return {ch: float(np.sqrt(np.mean(e[:, c] ** 2))) for c, ch in enumerate(CHANNELS)}


def _score(f: Fit, sessions: list[Session]) -> dict[str, Any]:
    return {
        'heldout_rmse': f.cv_rmse,
        'fit_rmse': f.rmse,
        'bic': f.bic,
        'chi2': f.chi2,
        'n_residuals': f.n_res,
        'n_parameters': f.k,
        'heldout_rmse_by_channel': _physical_rmse(f, sessions, True),
        'params': {k: v for k, v in f.values.items()},
    }


def _condition_table(before: Fit, after: Fit, sessions: list[Session]) -> list[dict[str, Any]]:
    b = by_condition(before.cv_z, sessions)
    a = by_condition(after.cv_z, sessions)
    out = []
    for eb, ea in zip(b, a, strict=True):
        rows = [
            {
                'bin': rb['bin'],
                'n': rb['n'],
                'heldout_rms_before': rb['rms'],
                'heldout_rms_after': ra['rms'],
            }
            for rb, ra in zip(eb['bins'], ea['bins'], strict=True)
        ]
        out.append({'condition': eb['condition'], 'channel': eb['channel'], 'bins': rows})
    return out


def build_report(
    net: Network,
    sessions: list[Session],
    res: Result,
    config_path: str,
    augmented: str | None,
    extra: dict[str, Any],
) -> dict[str, Any]:
    base, final = res.baseline, res.final
    base_params = param_report(base)
    priors = []
    for pr in net.priors:
        fitted = base_params.get(pr.name, {})
        priors.append(
            {
                'name': pr.name,
                'path': pr.path,
                'nominal': pr.nominal,
                'lower': pr.lower,
                'upper': pr.upper,
                'source': pr.source,
                'fitted_baseline': fitted.get('value'),
                'at_bound': fitted.get('at_bound', False),
                # measured on the subject (a dorsum map): fitted within its measurement error
                'measured': pr.source.startswith('measured:'),
            }
        )
    cands = []
    for r_i, rnd in enumerate(res.rounds):
        for c in rnd.candidates:
            prep = param_report(c.fit)
            cands.append(
                {
                    'effect': c.effect,
                    'round': r_i + 1,
                    'params': c.fit.effect_params(c.effect),
                    'heldout_rmse': c.fit.cv_rmse,
                    'delta_bic': c.delta_bic,
                    'heldout_gain_se': c.cv_gain_se,
                    'qualifies': c.qualifies,
                    'failed': c.fit.failed,
                    'fitted': c.fitted,
                    'identifiability': {
                        k: v for k, v in prep.items() if k.startswith(c.effect + '.')
                    },
                    'refitted_priors': c.fit.prior_values(),
                    'tempered_evidence': c.evidence,
                    'null_gain_se': c.null_gain_se,
                    'heldout_evidence': c.heldout_evidence,
                    'heldout_evidence_with_discrepancy': c.heldout_evidence_disc,
                    'null_gain_with_discrepancy_se': c.null_gain_disc_se,
                    'share_of_misfit': c.share,
                    'share_beyond_discrepancy': c.share_disc,
                    'misfit_p': c.misfit_p,
                    'chi2_statistics': c.stats,
                    'profile_rises': c.profile,
                    'discrepancy_scale': c.discrepancy_scale,
                    'bootstrap_inclusion': c.inclusion,
                    'at_bound': c.at_bound,
                    'open_profile': c.open_profile,
                    'mimicked_by_mismatch': c.mimicked,
                    'refined_from_chi2': c.refined_from,
                    'absorbs_misfit': c.absorbs,
                    'not_named_because': c.reasons,
                }
            )
    sel = []
    fr = param_report(final)
    creep = res.memory if res.memory.get('named_from_creep') else {}
    for e in res.selected:
        ident = {k.split('.', 1)[1]: v for k, v in fr.items() if k.startswith(e + '.')}
        by_creep = bool(creep) and e == res.selected[-1]
        if by_creep:  # named from the holds' creep: the intervals are the creep fit's
            ci = creep['creep_fit_ci95']
            unknown = [p for p in ident if p not in ci]
        else:
            ci = {p: v['ci95'] for p, v in ident.items() if 'ci95' in v}
            unknown = [p for p, v in ident.items() if not v['identifiable']]
        sel.append(
            {
                'effect': e,
                'params': final.effect_params(e),
                'ci95': ci,
                'unidentifiable': unknown,
                'explanation': catalogue.EXPLANATIONS[e],
                'named_by': 'creep' if by_creep else 'rule',
            }
        )
    amb = []
    if res.ambiguous:
        last = res.rounds[-1]
        for e in res.ambiguous:
            c = next(c for c in last.candidates if c.effect == e)
            amb.append(
                {
                    'effect': e,
                    'delta_bic': c.delta_bic,
                    'heldout_rmse': c.fit.cv_rmse,
                    'params': c.fit.effect_params(e),
                }
            )
    gb, ga = gap_of(base.cv_rmse), gap_of(final.cv_rmse)
    return {
        'tool': 'phrii-gap run',
        'model_config': config_path,
        'residual_units': 'heldout_rmse and rms values are in units of the measurement noise '
        '(1.0 = at the noise); *_by_channel are in rad and m',
        'sessions': [
            {
                'name': s.points.name,
                'n_points': s.points.n,
                'time_offset_s': s.points.time_offset,
                'noise_per_sample': dict(
                    zip(CHANNELS, map(float, s.points.noise_raw), strict=True)
                ),
                'calibration': [float(x) for x in cal],
            }
            for s, cal in zip(sessions, final.calibration, strict=True)
        ],
        'priors': priors,
        'baseline': {
            **_score(base, sessions),
            'misfit_p': res.gap_p,
            'identifiability': base_params,
        },
        'disagreement': [
            {k: v for k, v in d.items() if k != 'worst_rms'} for d in disagreement(base.z, sessions)
        ],
        'candidates': cands,
        'selected': sel,
        'ambiguous': amb,
        'ambiguous_effects': list(res.ambiguous),
        'rounds': [
            {'chosen': r.chosen, 'note': r.note, 'ambiguous': r.ambiguous} for r in res.rounds
        ],
        'after': {**_score(final, sessions), 'effects': list(res.selected)},
        'heldout_by_condition': _condition_table(base, final, sessions),
        'gap_reduction': (1.0 - ga / gb) if gb > 0 and res.selected else 0.0,
        'rmse_reduction': 1.0 - final.cv_rmse / base.cv_rmse,
        'sensitivity_to_priors': res.sensitivity,
        'memory': {
            **res.memory,
            'diagnosis': [m.as_dict() for m in diagnose([s.points for s in sessions], base.pred)],
        },
        'augmented_config': augmented,
        'outcome': res.outcome,
        'picked': res.picked,
        'model_form_error': _model_form(res, sessions)
        if res.outcome == 'model_form_error'
        else None,
        'free_priors': [
            {'name': p['name'], 'range': [p['lower'], p['upper']], 'fitted': p['fitted_baseline']}
            for p in priors
        ],
        **extra,
    }


def _model_form(res: Result, sessions: list[Session]) -> dict[str, Any]:
    """Where and how large the misfit is that no catalogued effect explains, and which
    candidates only absorb part of it."""
    base = res.baseline
    where = [
        {k: v for k, v in d.items() if k in ('condition', 'channel', 'statement', 'worst_rms')}
        for d in disagreement(base.cv_z, sessions)
    ]
    excess = max(base.chi2 - (base.n_res - base.k), 1e-9)
    absorbs = [
        {
            'effect': c.effect,
            'share_of_misfit': (base.chi2 - c.fit.chi2) / excess,
            'heldout_rmse': c.fit.cv_rmse,
            'not_named_because': c.reasons,
        }
        for c in (res.rounds[0].candidates if res.rounds else [])
        if c.absorbs
    ]
    return {
        'heldout_rmse': base.cv_rmse,
        'gap': gap_of(base.cv_rmse),
        'heldout_rmse_by_channel': _physical_rmse(base, sessions, True),
        'where': where,
        'absorbs_misfit': absorbs,
    }


def augmented_doc(
    config_path: str | Path,
    res: Result,
    source: str,
    subject: Network | None = None,
    calibration: dict[str, float] | None = None,
) -> dict[str, Any]:
    """The baseline YAML document with the selected effects on (fitted parameters and
    intervals) and the baseline's re-fitted multipliers baked into its values; with
    ``subject`` (a personalised network), that subject's geometry; with ``calibration``
    (``materials.NAME.modulus_scale`` factors of a dorsum map), those moduli scaled first."""
    doc = load_yaml(Path(config_path).read_text())
    out = unshared(doc)
    if subject is not None:
        out = write_geometry(out, subject)
        # the anatomy's priors (what was not measured) are this model's too
        known = {pr.get('path') for pr in (out.get('priors') or {}).values()}
        out['priors'] = dict(out.get('priors') or {})
        for pr in subject.priors:
            if pr.path not in known:
                out['priors'][pr.name] = pr.as_dict()
    final = res.final
    fr = param_report(final)
    # the map's calibration and the re-fitted multipliers, baked in together
    scales = dict(calibration or {})
    for path, v in final.prior_values().items():
        scales[path] = scales.get(path, 1.0) * v
    for path, v in scales.items():
        parts = path.split('.')
        if parts[0] == 'materials':
            m = out['materials'][parts[1]]
            m['modulus_pa'] = [float(x) * v for x in m['modulus_pa']]
        elif parts[0] == 'straps':
            for name, st in out['straps'].items():
                if parts[1] in ('*', name):
                    st['stiffness_n_per_m'] = float(st['stiffness_n_per_m']) * v
        elif parts[0] == 'bushings':
            for name, bu in out['bushings'].items():
                if parts[1] in ('*', name):
                    bu['stiffness_n_per_m'] = float(bu['stiffness_n_per_m']) * v
        elif parts[0] == 'sites':  # the tissue layers' thickness, as core.model scales it
            for name, site in out['sites'].items():
                if parts[1] in ('*', name):
                    for lay in site['normal_layers']:
                        if out['materials'][lay['material']].get('tissue', False):
                            lay['thickness_m'] = float(lay['thickness_m']) * v
    for pr in out.get('priors', {}).values():
        fv = final.prior_values().get(pr['path'])
        if fv is not None:
            pr['source'] = f'{pr.get("source", "")} [phrii-gap: x{fv:.3f} applied to the values]'
    effects = out.setdefault('effects', {}) or {}
    out['effects'] = effects
    for e in res.selected:
        ident = {k.split('.', 1)[1]: vv for k, vv in fr.items() if k.startswith(e + '.')}
        entry: dict[str, Any] = {'enabled': True}
        entry.update({p: float(x) for p, x in final.effect_params(e).items()})
        ci = {p: [float(a) for a in vv['ci95']] for p, vv in ident.items() if 'ci95' in vv}
        if ci:
            entry['ci95'] = ci
        entry['source'] = source
        effects[e] = entry
    return dict(out)


def figure_data(sessions: list[Session], res: Result) -> dict[str, Any]:
    """What :func:`draw_figures` plots, as plain arrays (it may run in another process)."""
    base, final = res.baseline, res.final
    tab = _condition_table(base, final, sessions)
    return {
        'points': [
            {
                'torque': s.points.torque,
                'pretension': s.points.pretension,
                'hold': np.array(s.points.kind) == 'hold',
                'y': s.points.y,
                't': s.points.t,
            }
            for s in sessions
        ],
        'base_pred': list(base.pred),
        'final_pred': list(final.pred),
        'base_z': base.z,
        'final_z': final.z,
        'conditions': [
            (f'{e["condition"]}: {b["bin"]}', b['heldout_rms_before'], b['heldout_rms_after'])
            for e in tab
            if e['channel'] == 'rotation_rad'
            for b in e['bins']
        ],
    }


def load_matplotlib() -> Any:
    """matplotlib's pyplot on the Agg (file) backend."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def draw_figures(data: dict[str, Any]) -> dict[str, bytes]:
    """The report's figures ({file name: PNG}) from :func:`figure_data`."""
    import io

    plt = load_matplotlib()

    files: dict[str, bytes] = {}

    def save(fig: Any, name: str) -> None:
        buf = io.BytesIO()
        fig.savefig(buf, format='png', dpi=90)
        plt.close(fig)
        files[name] = buf.getvalue()

    labels = ['rotation [mrad]', 'x [mm]', 'y [mm]']
    # measurement, baseline and augmented model against moment, per pretension
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for s_i, p in enumerate(data['points']):
        for c in range(3):
            ax = axes[c]
            for lv in sorted(set(np.round(p['pretension'], 1))):
                m = np.isclose(np.round(p['pretension'], 1), lv) & p['hold']
                o = np.argsort(p['torque'][m])
                line = ax.plot(
                    p['torque'][m][o],
                    1e3 * p['y'][m, c][o],
                    'o',
                    ms=3,
                    label=f'measured {lv:g} N' if s_i == 0 else None,
                )[0]
                first = c == 0 and lv == min(p['pretension'].round(1))
                ax.plot(
                    p['torque'][m][o],
                    1e3 * data['base_pred'][s_i][m, c][o],
                    ':',
                    color=line.get_color(),
                    label='baseline' if first else None,
                )
                ax.plot(
                    p['torque'][m][o],
                    1e3 * data['final_pred'][s_i][m, c][o],
                    '-',
                    color=line.get_color(),
                    lw=1,
                    label='augmented' if first else None,
                )
            ax.set_xlabel('MCP moment [N m]')
            ax.set_ylabel(labels[c])
            ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(
        'Dorsal attachment relative to the hand (holds): measured (dots), '
        'baseline (dotted), augmented (solid)'
    )
    fig.tight_layout()
    save(fig, 'gap_fit.png')
    # residuals before and after, against time
    fig, axes = plt.subplots(3, 1, figsize=(11, 7), sharex=True)
    t_all = np.concatenate([p['t'] + 1e3 * i for i, p in enumerate(data['points'])])
    for c in range(3):
        axes[c].plot(t_all, data['base_z'].reshape(-1, 3)[:, c], '.', ms=3, label='baseline')
        axes[c].plot(t_all, data['final_z'].reshape(-1, 3)[:, c], '.', ms=3, label='augmented')
        axes[c].axhspan(-2, 2, color='0.9')
        axes[c].set_ylabel(f'{CHANNELS[c]} [sigma]')
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel('time [s]')
    fig.suptitle('Residuals in units of the measurement noise (band: +-2 sigma)')
    fig.tight_layout()
    save(fig, 'gap_residuals.png')
    # held-out error per condition
    rows = data['conditions']
    fig, ax = plt.subplots(figsize=(8, 0.3 * len(rows) + 1.5))
    y = np.arange(len(rows))
    ax.barh(y + 0.2, [r[1] for r in rows], 0.4, label='baseline')
    ax.barh(y - 0.2, [r[2] for r in rows], 0.4, label='augmented')
    ax.set_yticks(y, [r[0] for r in rows], fontsize=7)
    ax.axvline(1.0, color='k', lw=0.8)
    ax.set_xlabel('held-out rms of the rotation residual [sigma]')
    ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, 'gap_conditions.png')
    return files


def _outcome(sens: dict[str, Any], same: str) -> str:
    """A sensitivity check's verdict: its changes, or ``same``."""
    if sens['outcome_changes']:
        return 'the outcome changes: ' + '; '.join(sens['changes']) + '.'
    return same


def _sd(v: float, unit: float, suffix: str) -> str:
    return f'sd {unit * v:g}{suffix}' if v > 0 else 'measurement error not stated'


def not_proposed_line(u: dict[str, Any], safe_deg: float | None) -> str:
    """The report's line for an experiment of the menu that is not proposed."""
    near = u.get('beyond_safe_rotation_under', '')
    peak = u.get('peak_rotation_deg', {})
    why = [f'turn over under {u["turns_over_under"]}'] if u['turns_over_under'] else []
    why += [f'rotate {peak[e]:.1f} deg under {e}' for e in near.split(', ') if e]
    within = f'; proposals stay within {safe_deg:.1f} deg under every rival' if safe_deg else ''
    return f'Not proposed: {u["description"]} (the attachment would {"; ".join(why)}{within}).'


def _next_lines(ne: dict[str, Any]) -> list[str]:
    """The report's section on the next session: what to run, why, what each explanation
    predicts it will show and what would confirm or reject it."""
    lines = ['## The next session', '', ne['description']]
    if 'csv' in ne:
        lines.append(
            f'(predicted separation {ne["separation_chi2"]:.0f} chi2 units; protocol in '
            f'`{ne["yaml"]}` for `phrii-gap synth --protocol`, schedule in `{ne["csv"]}`)'
        )
    if 'why' in ne:
        lines += ['', ne['why']]
    if 'then' in ne:
        lines += ['', f'Then analyse the sessions together: `{ne["then"]}`.']
    tests = ne.get('explanation_tests', [])
    if tests:
        lines += [
            '',
            '| explanation | telling step | predicted rotation change [deg] | '
            'the others [deg] | sd of a hold [deg] | confirmed if | rejected if |',
            '|---|---|---|---|---|---|---|',
        ]
        for t in tests:
            tell = t['telling_segment']
            if tell is None:
                continue
            others = ', '.join(f'{e} {v:+.3f}' for e, v in tell['others_deg'].items())
            lines.append(
                f'| {t["name"]} | {tell["torque_n_m"]:+.2f} N m at {tell["pretension_n"]:g} N | '
                f'{tell["rotation_change_deg"]:+.3f} | {others} | '
                f'{tell["standard_error_deg"]:.3f} | {t["confirmed_if"]} | {t["rejected_if"]} |'
            )
    lines += ['']
    lines += [not_proposed_line(u, ne.get('safe_rotation_deg')) for u in ne.get('not_proposed', [])]
    lines.append('')
    return lines


def _markdown(rep: dict[str, Any], figures: list[str]) -> str:
    b, a = rep['baseline'], rep['after']
    lines = ['# Gap report', '', f'Model: `{rep["model_config"]}`', '']
    lines += ['## Where the model fails', '']
    if rep['disagreement']:
        lines += [f'- {d["statement"]}' for d in rep['disagreement'][:8]]
    else:
        lines += ['- Nowhere beyond the noise: the baseline (priors re-fitted) fits.']
    diagnosis = rep.get('memory', {}).get('diagnosis', [])
    if diagnosis and rep['outcome'] != 'fits':
        lines += ['', '## Memory (holds at the same load)', '']
        lines += [f'- {m}' for m in statements(diagnosis)]
    lines += [
        '',
        '## Candidates (round 1 first)',
        '',
        '| round | effect | delta BIC | held-out rmse [sigma] | qualifies | parameters |',
        '|---|---|---|---|---|---|',
    ]
    for c in rep['candidates']:
        ps = ', '.join(f'{k}={v:.4g}' for k, v in c['params'].items())
        if not c.get('fitted', True):
            ps = f'not fitted: no creep in the holds ({ps})'
        lines.append(
            f'| {c["round"]} | {c["effect"]} | {c["delta_bic"]:.1f} | '
            f'{c["heldout_rmse"]:.3f} | {"yes" if c["qualifies"] else "no"} | {ps} |'
        )
    lines += ['', '## Result', '']
    if rep['selected']:
        for s in rep['selected']:
            ps = ', '.join(
                f'{k}={v:.4g}'
                + (
                    f' [{s["ci95"][k][0]:.3g}, {s["ci95"][k][1]:.3g}]'
                    if k in s['ci95']
                    else ' (not identifiable)'
                )
                for k, v in s['params'].items()
            )
            lines += [f'**{s["effect"]}**: {ps}', '', s['explanation'], '']
            if s.get('named_by') == 'creep':
                lines += [rep['rounds'][-1]['note'] + '.', '']
    elif rep.get('outcome') == 'model_form_error':
        mf = rep['model_form_error']
        lines += [
            '**Model-form error**: the baseline does not fit (held-out rmse '
            f'{mf["heldout_rmse"]:.2f} sigma, gap {mf["gap"]:.2f}) and no catalogued effect '
            'explains the misfit. No config written (use --pick to force one). '
            + (
                'The next session below separates the leading explanations.'
                if (rep.get('next_experiment') or {}).get('csv')
                else ''
            ),
            '',
        ]
        lines += [f'- {w["statement"]}' for w in mf['where'][:8]]
        lines += [
            f'- `{a["effect"]}` absorbs {a["share_of_misfit"]:.0%} of the misfit but is not '
            f'named: {"; ".join(a["not_named_because"])}'
            for a in mf['absorbs_misfit']
        ]
        lines += ['']
    elif rep['ambiguous']:
        lines += [
            '**Ambiguous**: '
            + ', '.join(e['effect'] for e in rep['ambiguous'])
            + ' explain the data about equally well; no config written (use --pick).',
            '',
        ]
    else:
        lines += ['**The model fits: no missing effect.**', '']
    if not rep.get('anatomy') and rep['outcome'] != 'fits':
        # another hand's misfit is mostly its geometry (docs/gap.md)
        lines += [
            "This analysis used the network's own hand. On other hands (SYNTHETIC suites, "
            "docs/gap.md) that hand's geometry made most of the misfit, and strap elasticity "
            'was named on 3 of 65 such hands with nothing hidden; with their measured anatomy '
            '(`--anatomy`) on none of 100.',
            '',
        ]
    if rep.get('next_experiment'):
        lines += _next_lines(rep['next_experiment'])
    lines += [
        f'Held-out rmse: {b["heldout_rmse"]:.3f} sigma before, {a["heldout_rmse"]:.3f} '
        f'after; gap reduction {rep["gap_reduction"]:.0%}.',
        '',
    ]
    sens = rep.get('sensitivity_to_priors') or {}
    if sens:
        lines += [
            f"With the prior ranges widened {sens['widen_factor']:g}x the baseline's held-out "
            f'rmse is {sens["baseline_heldout_rmse_widened"]:.3f} sigma; '
            + _outcome(sens, 'the outcome does not change.'),
            '',
        ]
    else:
        lines += ['The widened-prior check was not run.', '']
    an = rep.get('anatomy')
    if an:
        lines += [
            '## The subject (measured anatomy)',
            '',
            f'From `{an["file"]}`{" (SYNTHETIC)" if an.get("synthetic") else ""}: hand scale '
            f'{an["hand_scale"]:.3f} ({_sd(an["sd"]["hand_scale"], 1.0, "")}); the network is '
            "this subject's, not the shipped hand. Centres along each bone [mm] "
            f'({_sd(an["sd"]["centre_m"], 1e3, " mm")}):',
            '',
            '| group | network | measured |',
            '|---|---|---|',
        ]
        for g, c in an['network_centres_m'].items():
            m = an['centres_m'].get(g)
            lines.append(f'| {g} | {1e3 * c:.1f} | {"-" if m is None else f"{1e3 * m:.1f}"} |')
        lines.append('')
        if an.get('layers'):
            measured = ', '.join(f'{k} {v:.3g}x' for k, v in an['layers'].items())
            sd = an['sd'].get('layer', 0.0)
            lines += [
                f"Layers measured (thickness over the network's, sd {100 * sd:.0f}%): "
                f'{measured}; scaled at every site.',
                '',
            ]
        sens = an.get('sensitivity')
        if sens:
            n = len(sens['draws'])
            lines += [
                f'With the anatomy off by {n} draws of its stated error '
                + _outcome(sens, 'the outcome holds.'),
                '',
            ]
    lines += [
        '## Priors (re-fitted within these ranges)',
        '',
        'Measured: set from the subject (a dorsum map), re-fitted only within its measurement '
        "error; fitted: re-fitted within the prior's range.",
        '',
        '| prior | path | measured or fitted | range | baseline fit | source |',
        '|---|---|---|---|---|---|',
    ]
    for p in rep['priors']:
        v = p['fitted_baseline']
        how = 'measured' if p.get('measured') else 'fitted'
        lines.append(
            f'| {p["name"]} | `{p["path"]}` | {how} | {p["lower"]:.4g}-{p["upper"]:.4g} | '
            f'{v:.3f}{" (at bound)" if p["at_bound"] else ""} | {p["source"]} |'
            if v is not None
            else f'| {p["name"]} | `{p["path"]}` | {how} | - | - | |'
        )
    lines += ['']
    lines += [f'![{f}]({f})' for f in figures]
    return '\n'.join(lines) + '\n'


def write_outputs(
    outdir: Path,
    rep: dict[str, Any],
    augmented: dict[str, Any] | None,
    files: dict[str, str],
    figures: dict[str, bytes] | None = None,
) -> None:
    """Write the figures ({name: PNG}, from :func:`draw_figures`; none if None), extra
    files, the config, report.md and report.json (last)."""
    outdir.mkdir(parents=True, exist_ok=True)
    figures = figures or {}
    for name, png in figures.items():
        write_atomic(outdir / name, functools.partial(Path.write_bytes, data=png))
    for name, text in files.items():
        write_text_atomic(outdir / name, text)
    if augmented is not None:
        write_text_atomic(
            outdir / 'augmented_model.yaml',
            '# Augmented by phrii-gap (complete network; loads with '
            'network.load_network)\n' + dump_yaml(augmented),
        )
    write_text_atomic(outdir / 'report.md', _markdown(rep, list(figures)))
    write_text_atomic(outdir / 'report.json', json.dumps(rep, indent=1, default=float) + '\n')
