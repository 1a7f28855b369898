"""``phrii-gap``: the gap workflow on the command line.

    phrii-gap run --measured BAG [--measured BAG2] [--model CONFIG] --out DIR [--pick NAME]
                  [--anatomy ANATOMY.yaml] [--map MAP.yaml]
    phrii-gap synth --effect NAME|none [--effect NAME2] [--param NAME.P=V] --seed S
                    --out BAG --truth TRUTH.yaml
                    [--protocol maestro|full|short|low|tiny|steps|single|FILE]
                    [--noise-rotation RAD] [--noise-position M]
    phrii-gap synth --like TRUTH.yaml --seed S --out BAG --truth TRUTH2.yaml --protocol P
    phrii-gap plan --model CONFIG --protocol P [--effect NAME] [--out DIR]

Bad input ends with one line on stderr and exit status 1; nothing is half-written.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core.anatomy import centres, personalise
from ..core.calibration import calibrated, overrides_from_map
from ..core.errors import ConfigError, InputError, SolverError
from ..core.model import compile_model
from ..core.network import Network, parse_network
from ..gap import catalogue
from ..gap.data import make_points, read_measured
from ..gap.fit import Session
from ..gap.memory import memory_route
from ..gap.runner import Runner
from ..gap.synth import (
    SynthOptions,
    draw_effect,
    protocol_named,
    subject_anatomy,
    subject_of,
    synthesize,
    truth_of,
    write_synthetic,
)
from ..gap.truth.subject import draw_subject, subject_doc
from ..gap.workflow import (
    Options,
    alternatives,
    analyse,
    anatomy_sensitivity,
    withdraw_anatomy_fragile,
)
from ..io.background import Background
from ..io.config import default_model_config, load_anatomy, load_network
from ..io.errors import BagError, one_line
from ..io.interrupt import tool_main
from ..io.outdir import check_replaceable, output_folder
from ..io.stiffness_map import read_map_spread
from ..io.yamlio import check_writable_dir, dump_yaml, load_yaml, write_text_atomic

#: what a run and a plan write into their folders (an earlier run's folder is replaced whole)
RUN_OWNS = ('report.json', 'report.md', '*.png', 'augmented_model.yaml', 'next_experiment.*')
PLAN_OWNS = ('power.json', 'power.md')


def load_sessions(net: Network, bags: Sequence[str]) -> list[Session]:
    model = compile_model(net)
    out = []
    for bag in bags:
        sess, rel = read_measured(bag)
        pts = make_points(sess.schedule, rel, name=Path(bag).name)
        out.append(Session(pts, Runner(pts, sess.schedule, model)))
    return out


def cmd_run(args: argparse.Namespace) -> int:
    from ..gap.report import load_matplotlib

    # the figures are drawn in a process forked now: matplotlib's import (about 0.9 s)
    # runs beside the reading and the baseline fit, the drawing beside the next session's
    # choice
    with contextlib.ExitStack() as stack:
        figures = None if args.no_plots else stack.enter_context(Background(load_matplotlib))
        return _run(args, figures)


def _run(args: argparse.Namespace, figures: Background | None) -> int:
    from ..gap.experiment import decide, next_session, write_protocol
    from ..gap.report import augmented_doc, build_report, draw_figures, figure_data, write_outputs

    t0 = time.perf_counter()
    check_replaceable(args.out, RUN_OWNS, 'phrii-gap run')  # before the fit, not after it
    config = Path(args.model) if args.model else default_model_config()
    net = configured = load_network(config)  # before any anatomy
    calibration = None
    if args.map:
        # the live node's calibration of the dorsal tissue, the map's standard error as the
        # width of the priors it measures; before the anatomy (its checks refit from here)
        spread = read_map_spread(args.map)
        calibration = overrides_from_map(net, spread.k_mean_n_per_m)
        net = configured = calibrated(
            net, spread.k_mean_n_per_m, spread.k_sem_n_per_m, f'map {args.map}'
        )
    subject = None
    if args.anatomy:
        anat = load_anatomy(args.anatomy)
        try:
            subject = personalise(net, anat)
        except ConfigError as err:
            msg = f'anatomy file {args.anatomy}: {err}'
            raise ConfigError(msg) from err
        extra_an = {
            'file': str(args.anatomy),
            **anat.as_dict(),
            'network_centres_m': centres(net),
        }
        net = subject
    if args.pick is not None and args.pick not in catalogue.names():
        msg = f'--pick {args.pick}: not a catalogue effect ({", ".join(catalogue.names())})'
        raise ConfigError(msg)
    sessions = load_sessions(net, args.measured)
    opts = Options(
        jobs=args.jobs,
        pick=args.pick,
        sensitivity=not args.no_sensitivity,
        creep_screen=not args.no_creep,
    )
    res = analyse(net, sessions, opts)
    files: dict[str, str] = {}
    extra: dict[str, Any] = {}
    if subject is not None:
        if not args.no_sensitivity and res.outcome != 'fits' and anat.uncertain:
            extra_an['sensitivity'] = check = anatomy_sensitivity(
                configured,
                anat,
                sessions,
                res,
                Options(jobs=args.jobs, creep_screen=opts.creep_screen),
            )
            # a name that the anatomy's own measurement error undoes is not made
            if not res.picked:
                named = res.selected
                res = withdraw_anatomy_fragile(res, check)
                extra_an['withdrawn'] = [e for e in named if e not in res.selected]
        extra['anatomy'] = extra_an
    if not args.no_creep:
        # relaxation named from the holds' creep when the rule ends at a model-form error
        res = memory_route(net, sessions, res)
    if figures is not None:  # drawn while the next session is chosen
        figures.submit(draw_figures, figure_data(sessions, res))
    nxt = None
    if res.ambiguous and res.selected[-1:] != [args.pick]:
        nxt = decide(net, sessions, res)
    elif res.outcome == 'model_form_error' and not res.picked:
        measured = [k for k, v in (('anatomy', args.anatomy), ('map', args.map)) if v]
        if subject is not None and anat.layers:
            measured.append('layers')
        # the baseline of a recheck that withdrew a name: a rival the session separates
        alts = alternatives(
            net, configured, anat if subject is not None else None, sessions, res, opts
        )
        nxt = next_session(net, sessions, res, measured, alts)
    if nxt is not None:
        extra['next_experiment'] = nxt.summary
        if nxt.protocol is not None:
            # then the sessions are analysed together
            again = ' '.join(f'--measured {m}' for m in (*args.measured, 'NEW_SESSION'))
            given = [('--anatomy', args.anatomy), ('--map', args.map), ('--model', args.model)]
            more = ''.join(f' {k} {v}' for k, v in given if v)
            nxt.summary['then'] = f'phrii-gap run {again}{more} --out DIR'
            about: dict[str, Any] = {
                k: nxt.summary[k]
                for k in ('description', 'why', 'then', 'explanation_tests', 'predictions')
                if k in nxt.summary
            }
            files.update(write_protocol(nxt.protocol, 'next_experiment', about))
    aug = None
    aug_name = None
    if res.selected:
        aug = augmented_doc(
            config, res, f'phrii-gap fit on {", ".join(args.measured)}', subject, calibration
        )
        aug_name = 'augmented_model.yaml'
    extra['run_time_s'] = time.perf_counter() - t0
    if args.map:
        extra['map'] = {
            'file': str(args.map),
            'k_dorsum_mean_n_per_m': spread.k_mean_n_per_m,
            'k_dorsum_sem_n_per_m': spread.k_sem_n_per_m,
            'n_points': spread.n_points,
            'modulus_scales': calibration,
        }
    rep = build_report(net, sessions, res, str(config), aug_name, extra)
    with output_folder(args.out, RUN_OWNS, 'phrii-gap run') as tmp:
        write_outputs(tmp, rep, aug, files, None if figures is None else figures.result())
    found = {
        'named': ', '.join(res.selected),
        'ambiguous': 'ambiguous: ' + ', '.join(res.ambiguous),
        'fits': 'the model fits: no missing effect',
        'model_form_error': 'model-form error: no catalogued effect explains the misfit',
    }[res.outcome]
    if res.picked:
        found += f' ({args.pick} picked)'
    print(
        f'{found}; held-out rmse {res.baseline.cv_rmse:.3f} -> {res.final.cv_rmse:.3f} sigma; '
        f'report in {args.out}/report.md ({time.perf_counter() - t0:.1f} s)'
    )
    return 0


def _parse_params(items: Sequence[str]) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for it in items:
        try:
            key, val = it.split('=', 1)
            eff, p = key.split('.', 1)
            out.setdefault(eff, {})[p] = float(val)
        except ValueError:
            msg = f'--param {it!r}: expected EFFECT.PARAM=VALUE'
            raise ConfigError(msg) from None
    return out


def _effects_of(args: argparse.Namespace, rng: np.random.Generator) -> dict[str, dict[str, float]]:
    if not args.effect:
        msg = 'synth needs --effect (or --like TRUTH.yaml)'
        raise ConfigError(msg)
    names = [e for e in args.effect if e != 'none']
    if 'none' in args.effect and names:
        msg = '--effect none cannot be combined with other effects'
        raise ConfigError(msg)
    given = _parse_params(args.param)
    stray = set(given) - set(names)
    if stray:
        msg = f'--param given for effect(s) not hidden: {sorted(stray)}'
        raise ConfigError(msg)
    return {e: draw_effect(e, rng, given.get(e, {})) for e in names}


def cmd_synth(args: argparse.Namespace) -> int:
    config = Path(args.model) if args.model else default_model_config()
    net = load_network(config)
    rng = np.random.default_rng(args.seed)
    subj, engine = None, args.engine
    if args.like is not None:
        if args.effect or args.param or args.no_perturb or args.subject is not None:
            msg = '--like takes the effects, priors and subject from its TRUTH file'
            raise ConfigError(msg)
        effects, priors = truth_of(net, Path(args.like))
        subj, engine = subject_of(Path(args.like))
    else:
        effects, priors = _effects_of(args, rng), None
        if args.subject is not None:
            subj = draw_subject(np.random.default_rng(args.subject), args.subject_spread)
    doc = load_yaml(config.read_text())
    if subj is not None:
        doc = subject_doc(doc, subj)
        net = parse_network(doc)
    # measured before the session is written: a bad --anatomy-sd or folder writes nothing
    anat = None
    if args.anatomy:
        check_writable_dir(Path(args.anatomy).parent)
        sd_centre, sd_scale = args.anatomy_sd
        anat = subject_anatomy(
            net, subj, args.seed, sd_centre, sd_scale, args.fat_sd, args.layers_sd
        ).as_dict()
    protocol = protocol_named(args.protocol)
    opts = SynthOptions(
        torque_rate_hz=args.torque_rate,
        rotation_noise_rad=args.noise_rotation,
        position_noise_m=args.noise_position,
        perturb_priors=not args.no_perturb,
        mocap_rate_hz=args.mocap_rate,
    )
    syn = synthesize(
        net, effects, protocol, rng, opts, priors, doc if engine == 'winkler' else None
    )
    syn.truth['engine'] = engine
    if subj is not None:
        syn.truth['subject'] = subj
    out = Path(args.out)
    if out.exists():
        msg = f'output bag {out} already exists; not overwriting'
        raise BagError(msg)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f'.{out.name}.', dir=out.parent))
    try:
        write_synthetic(
            syn,
            tmp / 'bag',
            args.truth,
            {
                'seed': args.seed,
                'protocol': args.protocol,
                'model_config': str(config),
                'bag': str(out),
                **({'like': str(args.like)} if args.like else {}),
            },
            storage=args.storage,
        )
        os.replace(tmp / 'bag', out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if anat is not None:
        write_text_atomic(Path(args.anatomy), dump_yaml(anat))
    also = f' and {args.anatomy}' if args.anatomy else ''
    print(f'wrote {out} ({protocol.duration:.1f} s session), {args.truth}{also}')
    return 0


def cmd_plan(args: argparse.Namespace) -> int:
    from ..gap.experiment import power_report, subject_power, write_power

    if args.anatomy_sd and not args.subjects:
        msg = '--anatomy-sd needs --subjects (the shipped hand has no measured anatomy)'
        raise ConfigError(msg)
    if args.out is not None:
        check_replaceable(args.out, PLAN_OWNS, 'phrii-gap plan')  # before the work
    config = Path(args.model) if args.model else default_model_config()
    net = load_network(config)
    protocol = protocol_named(args.protocol)
    unknown = sorted(set(args.effect) - set(catalogue.names()))
    if unknown:
        msg = f'--effect {", ".join(unknown)}: not a catalogue effect'
        raise ConfigError(msg)
    rep = power_report(
        net,
        protocol,
        args.noise_rotation,
        args.noise_position,
        args.mocap_rate,
        effects=args.effect,
    )
    if args.subjects:
        rep['other_subjects'] = subject_power(
            net,
            load_yaml(config.read_text()),
            protocol,
            args.noise_rotation,
            args.noise_position,
            args.mocap_rate,
            args.subjects,
            args.subject_levels,
            effects=args.effect,
            engine=args.engine,
            rivals=args.rivals,
            anatomy_sd=tuple(args.anatomy_sd) if args.anatomy_sd else None,
        )
    if args.out is None:
        text = write_power(rep, None)
    else:
        with output_folder(args.out, PLAN_OWNS, 'phrii-gap plan') as tmp:
            text = write_power(rep, tmp)
    print(text, end='')
    return 0


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='phrii-gap', description=__doc__.split('\n')[0])
    sub = ap.add_subparsers(dest='cmd', required=True)
    r = sub.add_parser('run', help='find, name and add the missing effect')
    r.add_argument('--measured', action='append', required=True, help='session bag (repeatable)')
    r.add_argument('--model', help='network YAML (default: the shipped Maestro index finger)')
    r.add_argument('--out', required=True, help='output directory')
    r.add_argument('--pick', help='effect to select when the result is ambiguous')
    r.add_argument('--jobs', type=int, default=min(2, os.cpu_count() or 1))
    r.add_argument(
        '--no-sensitivity',
        action='store_true',
        help='skip the rechecks (widened priors, the anatomy off by its error) that may '
        'withdraw a name',
    )
    r.add_argument(
        '--no-plots', action='store_true', help='write no figures (saves 1-2 s a run in studies)'
    )
    r.add_argument(
        '--no-creep',
        action='store_true',
        help='do not use the creep during holds: relaxation is then fitted whatever the holds '
        'show, and not named from its creep after a model-form error',
    )
    r.add_argument(
        '--anatomy',
        help="the subject's measured anatomy (hand scale, plate and strap centres; "
        'docs/gap.md): the analysis model becomes that subject',
    )
    r.add_argument(
        '--map',
        help="the subject's dorsum stiffness map (phrii-indentation): calibrates the dorsal "
        'tissue as sim_node does, its standard error the width of that prior',
    )
    r.set_defaults(func=cmd_run)
    s = sub.add_parser('synth', help='write a synthetic session with hidden effects')
    s.add_argument(
        '--effect',
        action='append',
        default=[],
        help=f'none or one of {", ".join(catalogue.names())} (repeatable)',
    )
    s.add_argument(
        '--like',
        help='TRUTH.yaml of an earlier synth: the same truth model (effects and priors) '
        'in a new session (new noise, marker calibration and clock offset)',
    )
    s.add_argument('--param', action='append', default=[], help='EFFECT.PARAM=VALUE')
    s.add_argument('--seed', type=int, required=True)
    s.add_argument('--out', required=True, help='output bag directory')
    s.add_argument('--truth', required=True, help='TRUTH.yaml (the only place effects appear)')
    s.add_argument('--protocol', default='maestro')
    s.add_argument('--model')
    s.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    s.add_argument('--torque-rate', type=float, default=1000.0, help='[Hz]')
    s.add_argument('--no-perturb', action='store_true', help='truth priors at nominal')
    s.add_argument(
        '--subject',
        type=int,
        help='another subject: geometry, thicknesses and curves varied by this seed '
        '(ranges in docs/gap.md)',
    )
    s.add_argument('--subject-spread', type=float, default=1.0, help='scales the ranges')
    s.add_argument(
        '--engine',
        choices=('core', 'winkler'),
        default='core',
        help='truth physics: the model core, or plates on a Winkler foundation',
    )
    s.add_argument('--mocap-rate', type=float, default=100.0, help='[Hz]')
    s.add_argument(
        '--anatomy', help="also write the subject's measured anatomy here (for run --anatomy)"
    )
    s.add_argument(
        '--anatomy-sd',
        type=float,
        nargs=2,
        default=(0.0005, 0.01),
        metavar=('CENTRE_M', 'SCALE'),
        help='measurement error (sd) of the centres [m] and of the hand scale [1]',
    )
    s.add_argument(
        '--fat-sd',
        type=float,
        metavar='REL',
        help="with --anatomy: the dorsal fat layer's thickness measured too (as by "
        'ultrasound), with this relative error (sd), e.g. 0.1',
    )
    s.add_argument(
        '--layers-sd',
        type=float,
        metavar='REL',
        help='with --anatomy: every tissue layer (skin, dorsal fat, palmar pad) measured '
        'too, with this relative error (sd)',
    )
    s.add_argument(
        '--noise-rotation', type=float, default=SynthOptions.rotation_noise_rad, help='[rad]'
    )
    s.add_argument(
        '--noise-position', type=float, default=SynthOptions.position_noise_m, help='[m]'
    )
    s.set_defaults(func=cmd_synth)
    p = sub.add_parser('plan', help='smallest detectable magnitude of each effect')
    p.add_argument('--model')
    p.add_argument('--protocol', required=True)
    p.add_argument('--noise-rotation', type=float, default=0.002, help='per sample [rad]')
    p.add_argument('--noise-position', type=float, default=0.0002, help='per sample [m]')
    p.add_argument('--mocap-rate', type=float, default=100.0, help='[Hz]')
    p.add_argument(
        '--effect', action='append', default=[], help='only this effect (repeatable; default all)'
    )
    p.add_argument(
        '--subjects',
        type=int,
        default=0,
        help='also the power on this many other hands (each its own model-form error)',
    )
    p.add_argument(
        '--subject-levels',
        type=int,
        default=5,
        choices=range(1, 21),
        metavar='1..20',
        help='magnitudes tried on the other hands, from near absent to strong (default 5)',
    )
    p.add_argument(
        '--engine',
        choices=('core', 'winkler'),
        default='core',
        help="the other hands' physics with --subjects: the core, or plates on a Winkler "
        'foundation (as synth --engine)',
    )
    p.add_argument(
        '--rivals',
        action='store_true',
        help='with --subjects: fit every other effect too; a hand where a rival explains '
        'as much does not count (the effect would be confused with it)',
    )
    p.add_argument(
        '--anatomy-sd',
        type=float,
        nargs=2,
        metavar=('CENTRE_M', 'SCALE'),
        help='with --subjects: analyse each hand as run --anatomy would, its anatomy '
        'measured with this error',
    )
    p.add_argument('--out', help='directory for power.json and power.md')
    p.set_defaults(func=cmd_plan)
    return ap


@tool_main('phrii-gap')
def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (BagError, ConfigError, InputError, SolverError, OSError) as err:
        print(f'phrii-gap {args.cmd}: error: {one_line(err)}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
