"""``phrii-sim``: run the model on a named network, and summarise estimates.

* ``phrii-sim sweep``: the paper's Experiment 1 from our engine - a quasi-static
  sweep of MCP moment at several strap pretensions; writes ``sweep.csv`` and plots
  (angle vs moment per pretension, pressure per site).
* ``phrii-sim straps``: the paper's §3.1.3 strap-stiffness study - displacement, peak
  pressure and interface shear against strap stiffness per pretension, optionally with
  co-contraction thickening; writes ``straps.csv`` and ``straps.png`` and prints the
  stiffness best for each metric.
* ``phrii-sim summary``: per-condition table (estimates, angle, peak pressure,
  lift-off events) and plots from a bag recorded by ``phrii-replay``.
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import ConfigError, InputError, SolverError
from ..core.estimator import Estimator
from ..core.model import ContactState, Model, compile_model
from ..core.outputs import Estimate
from ..io.config import find_config, load_network
from ..io.errors import BagError, one_line
from ..io.interrupt import tool_main
from ..io.outdir import check_replaceable, output_folder
from ..io.yamlio import write_atomic, write_text_atomic

#: what each command writes into --out (an earlier run's folder is replaced whole)
OWNS = {
    'sweep': ('sweep.csv', 'sweep.png'),
    'straps': ('straps.csv', 'straps.png'),
    'summary': ('summary.md', 'summary.png'),
}


def _write_csv(rows: list[dict[str, Any]], path: Path) -> Path:
    """Rows (one dict each, same keys) to ``path``, atomically."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, buf.getvalue())
    return path


def _from_rest(model: Model, inputs: dict[str, float], torque: float) -> tuple[Estimate, Estimate]:
    """The estimates at rest (pretension only) and then with ``torque`` applied."""
    est = Estimator(model)
    zero = est.step(0.0, model.inputs(inputs)).estimate
    return zero, est.step(1.0, model.inputs({**inputs, 'mcp_torque': torque})).estimate


def sweep(config: str, moments: list[float], pretensions: list[float], out: Path) -> Path:
    """Quasi-static moment sweep per pretension; returns the CSV path."""
    model = compile_model(load_network(find_config(config)))
    rows: list[dict[str, Any]] = []
    for pre in pretensions:
        inputs = {f'pretension:{s}': pre for s in model.strap_names}
        for tq in moments:
            # each moment applied from rest at the pretension, as in the experiment (slip
            # is history: a sweep through all moments would carry it from one to the next)
            zero, e = _from_rest(model, inputs, tq)
            row: dict[str, Any] = {'pretension_n': pre, 'moment_nm': tq}
            for a, name in enumerate(model.attachment_names):
                row[f'{name}_angle_rad'] = e.rotation[a, 2] - zero.rotation[a, 2]
                row[f'{name}_dx_m'] = e.translation[a, 0] - zero.translation[a, 0]
                row[f'{name}_dy_m'] = e.translation[a, 1] - zero.translation[a, 1]
            for u, site in enumerate(model.site_names):
                row[f'{site}_pressure_pa'] = e.pressure[u]
                row[f'{site}_state'] = ContactState(int(e.state[u])).name
            for s, strap in enumerate(model.strap_names):
                row[f'{strap}_tension_n'] = e.strap_tension[s]
            rows.append(row)
    rows.sort(key=lambda r: (r['pretension_n'], r['moment_nm']))
    path = _write_csv(rows, out / 'sweep.csv')
    _sweep_plots(rows, model.site_names, model.attachment_names[0], out)
    return path


def strap_sweep(
    config: str,
    stiffnesses: list[float],
    pretensions: list[float],
    moment: float,
    thickening: list[float],
    out: Path,
) -> tuple[Path, list[str]]:
    """Strap stiffness sweep at one moment (applied from rest at each pretension); returns
    the CSV path and, per (thickening, pretension), the stiffness best for each metric."""
    net = load_network(find_config(config))
    rows: list[dict[str, Any]] = []
    for gain in thickening:
        base = net.with_effect('co_contraction_thickening', gain_m_per_nm=gain) if gain else net
        for k in stiffnesses:
            model = compile_model(base.with_effect('strap_elasticity', stiffness_n_per_m=k))
            att = model.attachment_names[0]
            for pre in pretensions:
                inputs = {f'pretension:{s}': pre for s in model.strap_names}
                zero, e = _from_rest(model, inputs, moment)
                rows.append(
                    {
                        'thickening_m_per_nm': gain,
                        'pretension_n': pre,
                        'strap_stiffness_n_per_m': k,
                        'moment_nm': moment,
                        f'{att}_angle_rad': abs(e.rotation[0, 2] - zero.rotation[0, 2]),
                        f'{att}_translation_m': float(
                            np.linalg.norm(e.translation[0] - zero.translation[0])
                        ),
                        'peak_pressure_pa': e.peak_pressure,
                        'shear_total_n': float(np.abs(e.tangential_force).sum()),
                        'strap_tension_max_n': float(e.strap_tension.max(initial=0.0)),
                    }
                )
    rows.sort(
        key=lambda r: (r['thickening_m_per_nm'], r['pretension_n'], r['strap_stiffness_n_per_m'])
    )
    path = _write_csv(rows, out / 'straps.csv')
    angle = next(c for c in rows[0] if c.endswith('_angle_rad'))
    best = []
    for gain in thickening:
        for pre in pretensions:
            sel = [r for r in rows if r['thickening_m_per_nm'] == gain and r['pretension_n'] == pre]
            pick = {
                m: min(sel, key=lambda r: float(r[m]))['strap_stiffness_n_per_m']
                for m in (angle, 'peak_pressure_pa', 'shear_total_n')
            }
            best.append(
                f'thickening {gain:g} m/(N m), pretension {pre:g} N: least rotation at '
                f'{pick[angle]:g} N/m, least peak pressure at {pick["peak_pressure_pa"]:g} N/m, '
                f'least shear at {pick["shear_total_n"]:g} N/m'
            )
    _strap_plots(rows, angle, out)
    return path, best


def _strap_plots(rows: list[dict[str, Any]], angle: str, out: Path) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    metrics = (  # column, scale to the plotted unit, axis label
        (angle, 180.0 / np.pi, 'rotation [deg]'),
        ('peak_pressure_pa', 1e-3, 'peak pressure [kPa]'),
        ('shear_total_n', 1.0, 'interface shear, sum over sites [N]'),
    )
    keys = sorted({(r['thickening_m_per_nm'], r['pretension_n']) for r in rows})
    for gain, pre in keys:
        sel = [r for r in rows if (r['thickening_m_per_nm'], r['pretension_n']) == (gain, pre)]
        k = [r['strap_stiffness_n_per_m'] for r in sel]
        label = f'{pre:g} N' + (f', thickening {gain:g}' if gain else '')
        for a, (col, scale, name) in zip(ax, metrics, strict=True):
            a.semilogx(k, [r[col] * scale for r in sel], 'o-' if not gain else 's--', label=label)
            a.set_ylabel(name)
    for a in ax:
        a.set_xlabel('strap stiffness [N/m]')
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8, title='pretension')
    fig.suptitle(f'strap stiffness at {rows[0]["moment_nm"]:g} N m (paper §3.1.3)')
    fig.tight_layout()
    tmp = out / '.straps.png.tmp.png'
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(out / 'straps.png')


def _sweep_plots(rows: list[dict[str, Any]], sites: tuple[str, ...], att: str, out: Path) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    pres = sorted({r['pretension_n'] for r in rows})
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for pre in pres:
        sel = [r for r in rows if r['pretension_n'] == pre]
        m = [r['moment_nm'] for r in sel]
        ax[0].plot(m, [np.degrees(r[f'{att}_angle_rad']) for r in sel], 'o-', label=f'{pre:g} N')
    ax[0].set_xlabel('MCP moment [N m] (+ extension)')
    ax[0].set_ylabel(f'{att} rotation [deg]')
    ax[0].legend(title='pretension')
    ax[0].grid(alpha=0.3)
    sel = [r for r in rows if r['pretension_n'] == pres[len(pres) // 2]]
    for site in sites:
        ax[1].plot(
            [r['moment_nm'] for r in sel],
            [r[f'{site}_pressure_pa'] / 1e3 for r in sel],
            'o-',
            label=site,
        )
    ax[1].set_xlabel('MCP moment [N m]')
    ax[1].set_ylabel(f'pressure [kPa] at {pres[len(pres) // 2]:g} N pretension')
    ax[1].legend(fontsize=8)
    ax[1].grid(alpha=0.3)
    fig.tight_layout()
    tmp = out / '.sweep.png.tmp.png'
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(out / 'sweep.png')


def summary(estimates: Path, out: Path) -> str:
    """Per-condition summary of a replay output bag (conditions from the recorded inputs)."""
    from ..io import bags as bagio

    st = bagio.read_streams(
        estimates,
        {
            '/phrii/relative_displacement': 'phrii_msgs/msg/RelativeDisplacement',
            '/phrii/pressure_map': 'phrii_msgs/msg/PressureMap',
            '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
        },
        optional=['/diagnostics'],
    )
    disp = st['/phrii/relative_displacement'].msgs
    press = {
        (m.header.stamp.sec, m.header.stamp.nanosec): m for m in st['/phrii/pressure_map'].msgs
    }
    if not disp:
        msg = f'{estimates}: no estimates recorded'
        raise BagError(msg)
    valid = [m for m in disp if m.valid]
    groups: dict[tuple[float, float], list[Any]] = {}
    for m in valid:
        key = (round(float(np.mean(m.strap_tension)), 1), round(m.input_torque, 2))
        groups.setdefault(key, []).append(m)
    lines = [
        '| pretension [N] | torque [N m] | estimates | angle [deg] | angle sd [deg] '
        '| peak pressure [kPa] | peak sd [kPa] | first order trusted | lift-off sites '
        '| why not trusted (most often) |',
        '|---|---|---|---|---|---|---|---|---|---|',
    ]
    table = []
    for (pre, tq), ms in sorted(groups.items()):
        if len(ms) < 20:  # ramps pass through many values: report the held conditions
            continue
        ang = np.degrees([m.rotation[0].z for m in ms])
        pk = [
            press[(m.header.stamp.sec, m.header.stamp.nanosec)]
            for m in ms
            if (m.header.stamp.sec, m.header.stamp.nanosec) in press
        ]
        peak = max((p.peak_pressure for p in pk), default=0.0) / 1e3
        lifted = sorted(
            {p.name[i] for p in pk for i, s in enumerate(p.state) if s == ContactState.LIFTED_OFF}
        )
        # the estimates' own standard deviations (bags recorded before they existed, or
        # with the node's uncertainty off, have none: '-')
        ang_sd = [np.degrees(m.rotation_std[0].z) for m in ms if _has(m, 'rotation_std')]
        pk_sd = [p.peak_pressure_std / 1e3 for p in pk if _has(p, 'pressure_std')]
        banded = [m for m in ms if _has(m, 'rotation_std')]
        trusted = [bool(m.uncertainty_trusted) for m in banded]
        lines.append(
            f'| {pre:g} | {tq:+.2f} | {len(ms)} | {np.mean(ang):+.2f} | '
            f'{f"{np.mean(ang_sd):.3f}" if ang_sd else "-"} | {peak:.1f} | '
            f'{f"{np.mean(pk_sd):.2f}" if pk_sd else "-"} | '
            f'{f"{100.0 * np.mean(trusted):.0f}%" if trusted else "-"} | '
            f'{", ".join(lifted) or "-"} | {_untrusted_because(banded)} |'
        )
        table.append((pre, tq, float(np.mean(ang))))
    invalid = len(disp) - len(valid)
    diag = st.get('/diagnostics')
    skipped = '?'
    if diag is not None and diag.msgs:
        kv = {v.key: v.value for v in diag.msgs[-1].status[0].values}
        skipped = kv.get('skipped_inputs', '?')
    text = (
        f'# phrii replay summary\n\n{len(disp)} estimates ({invalid} invalid), '
        f'{skipped} inputs skipped by the node (it solves the newest input when inputs '
        f'arrive faster than it can solve).\n\n' + '\n'.join(lines) + '\n'
    )
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / 'summary.md', text)
    _summary_plot(valid, press, out)
    return text


def _untrusted_because(banded: list[Any]) -> str:
    """The two reasons most often given for an untrusted band, each with the share of the
    estimates (with a band) that gave it; '-' for none (or a bag recorded before the
    messages named them)."""
    why = Counter(r for m in banded for r in getattr(m, 'untrusted_because', ()))
    top = why.most_common(2)
    return ', '.join(f'{r} {100.0 * c / len(banded):.0f}%' for r, c in top) or '-'


def _has(msg: Any, field: str) -> bool:
    """``msg`` has a non-empty ``field`` (bags recorded before it existed have none)."""
    v = getattr(msg, field, None)
    return v is not None and len(v) > 0


def _summary_plot(valid: list[Any], press: dict[tuple[int, int], Any], out: Path) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    t = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in valid])
    t -= t[0]
    fig, ax = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    ax[0].plot(t, [m.input_torque for m in valid], lw=0.8)
    ax[0].set_ylabel('MCP torque [N m]')
    for a in range(len(valid[0].link)):
        rot = np.degrees([m.rotation[a].z for m in valid])
        ax[1].plot(t, rot, lw=0.8, label=valid[0].link[a])
        sd = np.array(
            [np.degrees(m.rotation_std[a].z) if _has(m, 'rotation_std') else np.nan for m in valid]
        )
        if np.isfinite(sd).any():  # the 95% band of the estimate
            ax[1].fill_between(t, rot - 1.96 * sd, rot + 1.96 * sd, alpha=0.25, lw=0)
    ax[1].set_ylabel('rotation [deg]')
    ax[1].legend(fontsize=8)
    pk = [press.get((m.header.stamp.sec, m.header.stamp.nanosec)) for m in valid]
    names: list[str] = next((p.name for p in pk if p is not None), [])
    for i, n in enumerate(names):
        pr = np.array([p.pressure[i] / 1e3 if p is not None else np.nan for p in pk])
        ax[2].plot(t, pr, lw=0.8, label=n)
        sd = np.array(
            [
                p.pressure_std[i] / 1e3 if p is not None and _has(p, 'pressure_std') else np.nan
                for p in pk
            ]
        )
        if np.isfinite(sd).any():
            ax[2].fill_between(t, pr - 1.96 * sd, pr + 1.96 * sd, alpha=0.2, lw=0)
    ax[2].set_ylabel('pressure [kPa]')
    ax[2].set_xlabel('time [s]')
    ax[2].legend(fontsize=7, ncol=3)
    fig.tight_layout()
    write_atomic(out / 'summary.png', lambda tmp: fig.savefig(tmp, dpi=100, format='png'))
    plt.close(fig)


@tool_main('phrii-sim')
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='phrii-sim', description=__doc__.split('\n\n')[0])
    sub = ap.add_subparsers(dest='cmd', required=True)
    sw = sub.add_parser('sweep', help='Experiment 1: moment sweep per pretension -> CSV and plots')
    st = sub.add_parser('straps', help='§3.1.3: strap stiffness sweep -> CSV, plots, best')
    for p in (sw, st):
        p.add_argument(
            '--config', default='maestro_index', help='network YAML path or name in config/'
        )
        p.add_argument('--pretensions', type=float, nargs='+', default=[2.0, 5.0, 8.0])
    sw.add_argument(
        '--moments',
        type=float,
        nargs='+',
        default=[-0.5, -0.4, -0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3, 0.4, 0.5],
    )
    sw.add_argument('--out', type=Path, default=Path('out/sweep'))
    st.add_argument(
        '--stiffness',
        type=float,
        nargs='+',
        default=[2e3, 5e3, 1e4, 2e4, 5e4, 1e5, 3e5, 1e6],
        help='strap stiffnesses [N/m]',
    )
    st.add_argument('--moment', type=float, default=0.3, help='MCP moment [N m], + extension')
    st.add_argument(
        '--thickening',
        type=float,
        nargs='+',
        default=[0.0, 0.004],
        help='co-contraction thickening gains [m per N m] (0: off)',
    )
    st.add_argument('--out', type=Path, default=Path('out/straps'))
    sm = sub.add_parser('summary', help='per-condition summary of a phrii-replay output bag')
    sm.add_argument('estimates', type=Path)
    sm.add_argument('--out', type=Path, default=Path('out/summary'))
    args = ap.parse_args(argv)
    try:
        owns = OWNS[args.cmd]
        check_replaceable(args.out, owns, f'phrii-sim {args.cmd}')  # before the work
        with output_folder(args.out, owns, f'phrii-sim {args.cmd}') as tmp:
            if args.cmd == 'sweep':
                sweep(args.config, args.moments, args.pretensions, tmp)
                said = f'phrii-sim: wrote {args.out / "sweep.csv"} and {args.out / "sweep.png"}'
            elif args.cmd == 'straps':
                _, best = strap_sweep(
                    args.config,
                    args.stiffness,
                    args.pretensions,
                    args.moment,
                    args.thickening,
                    tmp,
                )
                said = '\n'.join(best)
                said += (
                    f'\nphrii-sim: wrote {args.out / "straps.csv"} and {args.out / "straps.png"}'
                )
            else:
                said = summary(args.estimates, tmp)
        print(said)
    except (ConfigError, BagError, InputError, SolverError, OSError) as err:
        print(f'phrii-sim: {one_line(err)}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
