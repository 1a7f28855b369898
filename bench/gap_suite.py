"""The mismatched suite of issue 13 (SYNTHETIC sessions in a temporary directory): sessions
whose truth the analysis model did not make -- other subjects' networks (``synth
--subject``) and plates on a Winkler foundation (``synth --engine winkler``) -- with
nothing hidden and with each catalogue effect hidden, each analysed by ``phrii-gap run``.
Prints one row per session and the counts (false positives, right names, wrong names).

    .venv/bin/python bench/gap_suite.py [--nulls 5] [--base 100] [--protocol short]
        [--parallel 2] [--only null|effects] [--engine core|winkler] [--model NET.yaml]
        [--json OUT.json]
    .venv/bin/python bench/gap_suite.py --rescore OUT.json [OUT2.json ...]
    .venv/bin/python bench/gap_suite.py --hide strap_elasticity.stiffness_n_per_m=4500 \
        --base 1130 --hands 5            # one effect at one magnitude on 5 other hands
    .venv/bin/python bench/gap_suite.py --anatomy-sd 0.0005 0.01 --decide 2 ...
        # and after an ambiguous outcome, up to 2 deciding sessions (synth --like)
    .venv/bin/python bench/gap_suite.py --detectable PLAN/power.json --engine core ...
        # each effect at a magnitude plan --subjects calls detectable (issue 13, item 5)

``--base`` offsets every seed, so a reviewer can run sessions this project never saw.
``--rescore`` applies the current naming rule (``workflow.apply_gates``) to the round-1
statistics kept in suite JSON files, without fitting: a rule change scored offline. (Later
rounds and the held-out side of the ambiguity test need the fits: a rival within
``AMBIGUITY_BIC`` counts as ambiguous there.)
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

EFFECTS = (
    'tissue_strain_stiffening',
    'co_contraction_thickening',
    'series_compliance',
    'interface_slip',
    'viscoelastic_relaxation',
    'strap_elasticity',
)
GAP = [sys.executable, '-m', 'phrii_sim_node.cli.gap']
KEEP: Path | None = None  # --keep: sessions kept here and re-used by later runs
JOBS = 1
MODEL: list[str] = []  # --model: the analysis network (default: the shipped one)
ANATOMY_SD: tuple[float, float] | None = None  # --anatomy-sd
PARAM: list[str] = []  # --hide: the hidden effect's parameter (default: drawn by synth)
DECIDE = 0  # --decide: sessions written and analysed after an undecided outcome
FAT_SD: float | None = None  # --fat-sd
LAYERS_SD: float | None = None  # --layers-sd
SENSITIVITY = False  # --sensitivity: the runs recheck their names (the default run)
#: the outcomes after which the report proposes a next session (--decide runs it)
UNDECIDED = ('ambiguous', 'model_form_error')
#: --detectable: per effect (parameter, plan's smallest detectable level on other hands, its
#: strongest level detectable there, 'above' or 'below'); None: not given
DETECTABLE: dict[str, tuple[str, float, float, str]] | None = None
DETECTABLE_ENGINE = 'core'  # the truth plan --subjects drew the other hands with


def detectable_ranges(power: Path) -> dict[str, tuple[str, float, float, str]]:
    """The magnitudes ``plan --subjects`` calls detectable on other hands, per effect:
    from its smallest detectable level to the strongest level detectable on as many hands
    (a level where some hands' plates turn over is not counted). An effect detectable at
    no level is left out."""
    from phrii_sim_node.gap.experiment import SUBJECT_QUANTILE

    global DETECTABLE_ENGINE
    try:
        others = json.loads(power.read_text())['other_subjects']
        effects, DETECTABLE_ENGINE = others['effects'], others['engine']
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise SystemExit(
            f'--detectable {power}: not a power.json of plan --subjects ({err})'
        ) from None
    out = {}
    for e, v in effects.items():
        if v.get('smallest_detectable') is None:
            continue
        p = v['parameter']
        ok = [
            float(lv[p])
            for lv in v['levels']
            if lv['detectable_on'] >= SUBJECT_QUANTILE and not lv.get('turned_over_on')
        ]
        strongest = max(ok) if v['direction'] == 'above' else min(ok)
        out[e] = (p, float(v['smallest_detectable']), strongest, v['direction'])
    return out


def detectable_param(effect: str, engine: str, seed: int) -> list[str]:
    """--param of a session with ``effect`` hidden at a magnitude plan calls detectable:
    drawn log-uniformly in that range, seeded by the session."""
    import numpy as np

    if DETECTABLE is None or effect not in DETECTABLE or engine != DETECTABLE_ENGINE:
        return []
    p, lo, hi, _ = DETECTABLE[effect]
    u = np.random.default_rng([seed, 13]).uniform()
    return ['--param', f'{effect}.{p}={float(np.exp(np.log(lo) + u * np.log(hi / lo))):.6g}']


def is_detectable(row: dict[str, Any]) -> bool | None:
    """Whether a session's hidden effect is at a magnitude plan calls detectable (None:
    no --detectable given, nothing hidden, or another truth than plan's)."""
    from phrii_sim_node.io.yamlio import load_yaml

    effect = row['hidden']
    if DETECTABLE is None or effect == 'none' or row['engine'] != DETECTABLE_ENGINE:
        return None
    if effect not in DETECTABLE:
        return False
    p, lo, _, direction = DETECTABLE[effect]
    v = float(load_yaml(row['truth'])['effects'][effect][p])
    return v >= lo if direction == 'above' else v <= lo


def one(tmp: Path, engine: str, effect: str, seed: int, protocol: str) -> dict[str, Any]:
    name = f'{engine}_{effect}_{seed}'
    bag, truth, out = tmp / name, tmp / f'{name}_TRUTH.yaml', tmp / f'{name}_out'
    eff = ['--effect', effect]
    synth = [*GAP, 'synth', *eff, '--seed', str(seed), '--subject', str(seed)]
    synth += ['--engine', engine, '--protocol', protocol, '--torque-rate', '200', *PARAM]
    synth += detectable_param(effect, engine, seed) if not PARAM else []
    kept = KEEP / name if KEEP else None
    if kept is not None and (kept / 'TRUTH.yaml').exists():
        bag, hidden = kept / 'bag', (kept / 'TRUTH.yaml').read_text()  # a kept session
    else:
        made = subprocess.run(
            [*synth, '--out', str(bag), '--truth', str(truth)], capture_output=True, text=True
        )
        if made.returncode != 0:  # a row of its own, the suite goes on
            return {'name': name, 'error': ['synth: ' + made.stderr.strip().splitlines()[-1]]}
        hidden = truth.read_text()
        truth.unlink()  # the run never sees the truth
        if kept is not None:  # kept apart from the run's directory, for re-runs
            kept.mkdir(parents=True)
            shutil.copytree(bag, kept / 'bag')
            (kept / 'TRUTH.yaml').write_text(hidden)
    t0 = time.perf_counter()
    opts = [*([] if SENSITIVITY else ['--no-sensitivity']), '--jobs', str(JOBS), *MODEL]
    if ANATOMY_SD is not None:  # what the experimenter measured on this hand
        anat = tmp / f'{name}_ANATOMY.yaml'
        anat.write_text(anatomy_of(hidden, *ANATOMY_SD, FAT_SD, LAYERS_SD))
        opts += ['--anatomy', str(anat)]
    run = [*GAP, 'run', '--measured', str(bag), '--out', str(out), *opts]
    proc = subprocess.run(run, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return {'name': name, 'error': proc.stderr.strip().splitlines()[-1:]}
    rep = json.loads((out / 'report.json').read_text())
    named = [s['effect'] for s in rep['selected']]
    truth_eff = [] if effect == 'none' else [effect]
    verdict = judged(named, truth_eff)
    extra: dict[str, Any] = {}
    if DECIDE and rep.get('outcome') in UNDECIDED:
        extra['deciding'] = deciding(tmp, name, bag, hidden, opts, out, seed, truth_eff)
    row = {
        **extra,
        'name': name,
        'engine': engine,
        'hidden': effect,
        'seed': seed,
        'outcome': rep.get('outcome'),
        'named': named,
        'ambiguous': rep['ambiguous_effects'],
        'verdict': verdict,
        'baseline_heldout': rep['baseline']['heldout_rmse'],
        'after_heldout': rep['after']['heldout_rmse'],
        'wall_s': wall,
        'truth': hidden,
        'candidates': [
            {
                k: c.get(k)
                for k in (
                    'effect',
                    'round',
                    'delta_bic',
                    'tempered_evidence',
                    'null_gain_se',
                    'heldout_evidence',
                    'heldout_evidence_with_discrepancy',
                    'null_gain_with_discrepancy_se',
                    'share_of_misfit',
                    'share_beyond_discrepancy',
                    'misfit_p',
                    'chi2_statistics',
                    'profile_rises',
                    'heldout_gain_se',
                    'discrepancy_scale',
                    'at_bound',
                    'open_profile',
                    'bootstrap_inclusion',
                    'mimicked_by_mismatch',
                    'refined_from_chi2',
                    'not_named_because',
                    'params',
                    'qualifies',
                )
            }
            for c in rep['candidates']
        ],
        'free_priors': rep.get('free_priors'),
    }
    return {**row, 'detectable': is_detectable(row)}


def judged(named: list[str], truth_eff: list[str]) -> str:
    if named:
        return 'right' if named == truth_eff else 'wrong'
    return 'missed' if truth_eff else 'ok'


def final(row: dict[str, Any]) -> str:
    """A row's verdict after its deciding sessions ('ambiguous' if it stayed so)."""
    steps = [s for s in row.get('deciding', []) if 'verdict' in s]
    if steps:
        return str(steps[-1]['verdict'])
    return 'ambiguous' if row['ambiguous'] else str(row['verdict'])


def tally(rows: list[dict[str, Any]]) -> str:
    """Right, wrong, ambiguous and not named, in one session and after the deciding ones."""
    one = [r['verdict'] if not r['ambiguous'] else 'ambiguous' for r in rows]
    fin = [final(r) for r in rows]
    return (
        f'{one.count("right")} of {len(rows)} right in one session '
        f'({one.count("ambiguous")} ambiguous), {fin.count("right")} with the deciding '
        f'sessions ({fin.count("ambiguous")} ambiguous); {fin.count("wrong")} wrong'
    )


def deciding(
    tmp: Path,
    name: str,
    bag: Path,
    hidden: str,
    opts: list[str],
    out: Path,
    seed: int,
    truth_eff: list[str],
) -> list[dict[str, Any]]:
    """The next-session loop of an undecided session (ambiguous, or a model-form error):
    up to DECIDE times, the experiment the last report proposes is written on the same
    truth (``synth --like``, a new session: its own noise and calibration) and all sessions
    are analysed together. Each step's outcome is kept; the loop ends at the first outcome
    that names an effect or fits, or when no experiment is proposed or synth refuses it
    (the plate turned over)."""
    like = tmp / f'{name}_LIKE.yaml'
    like.write_text(hidden)  # synth reads it; the runs never do
    bags = [bag]
    steps: list[dict[str, Any]] = []
    for k in range(1, DECIDE + 1):
        proposal = out / 'next_experiment.yaml'
        asked = json.loads((out / 'report.json').read_text()).get('next_experiment', {})
        if not proposal.is_file():
            steps.append({'sessions': len(bags), 'stop': 'no experiment proposed'})
            break
        nxt, truth = tmp / f'{name}_decide{k}', tmp / f'{name}_decide{k}_TRUTH.yaml'
        synth = [*GAP, 'synth', '--like', str(like), '--seed', str(seed + 100000 * k)]
        synth += ['--out', str(nxt), '--truth', str(truth), '--protocol', str(proposal)]
        made = subprocess.run([*synth, '--torque-rate', '200'], capture_output=True, text=True)
        truth.unlink(missing_ok=True)  # the run never sees the truth
        if made.returncode != 0:
            steps.append({'sessions': len(bags), 'stop': made.stderr.strip().splitlines()[-1]})
            break
        bags.append(nxt)
        out = tmp / f'{name}_out{k + 1}'
        measured = [a for b in bags for a in ('--measured', str(b))]
        t0 = time.perf_counter()
        proc = subprocess.run(
            [*GAP, 'run', *measured, '--out', str(out), *opts], capture_output=True, text=True
        )
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            steps.append({'sessions': len(bags), 'stop': proc.stderr.strip().splitlines()[-1]})
            break
        rep = json.loads((out / 'report.json').read_text())
        named = [s['effect'] for s in rep['selected']]
        steps.append(
            {
                'sessions': len(bags),
                'experiment': asked.get('description', ''),
                'outcome': rep['outcome'],
                'named': named,
                'ambiguous': rep['ambiguous_effects'],
                'verdict': 'ambiguous' if rep['ambiguous_effects'] else judged(named, truth_eff),
                'wall_s': wall,
            }
        )
        if rep['outcome'] not in UNDECIDED:
            break
    like.unlink()
    return steps


def anatomy_of(
    truth_text: str,
    sd_centre_m: float,
    sd_scale: float,
    sd_fat: float | None = None,
    sd_layers: float | None = None,
) -> str:
    """The measured anatomy of a session's truth (the subject's network, its hand scale
    and centres with seeded measurement error, and with ``sd_fat`` its dorsal fat layer's
    thickness, with ``sd_layers`` every tissue layer's: what ``synth --anatomy [--fat-sd |
    --layers-sd]`` writes)."""
    from phrii_sim_node.core.network import parse_network
    from phrii_sim_node.gap.synth import subject_anatomy
    from phrii_sim_node.gap.truth.subject import subject_doc
    from phrii_sim_node.io.config import default_model_config
    from phrii_sim_node.io.yamlio import dump_yaml, load_yaml

    t = load_yaml(truth_text)
    made_from = Path(t['model_config'])  # a kept session's may be gone: the shipped one
    doc = load_yaml((made_from if made_from.is_file() else default_model_config()).read_text())
    subj = t.get('subject')
    net = parse_network(subject_doc(doc, subj) if subj else doc)
    anat = subject_anatomy(net, subj, int(t['seed']), sd_centre_m, sd_scale, sd_fat, sd_layers)
    return dump_yaml(anat.as_dict())


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact binomial interval of k successes in n."""
    from scipy.stats import beta

    a = (1.0 - level) / 2.0
    lo = 0.0 if k == 0 else float(beta.ppf(a, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1.0 - a, k + 1, n - k))
    return lo, hi


def rate(k: int, n: int) -> str:
    """'k of n (p%, 95% CI [lo, hi]%)', Clopper-Pearson."""
    if n == 0:
        return '0 of 0'
    lo, hi = clopper_pearson(k, n)
    return f'{k} of {n} ({100 * k / n:.0f}%, 95% CI {100 * lo:.0f}-{100 * hi:.0f}%)'


def rates(rows: list[dict[str, Any]]) -> list[str]:
    """The error rates of the whole loop (one session, then the proposed ones): sessions
    with a wrong name (nulls and effects), nulls named, effects named right; per engine."""
    out = []
    for engine in sorted({r['engine'] for r in rows}):
        mine = [r for r in rows if r['engine'] == engine]
        fin = [final(r) for r in mine]
        effs = [r for r in mine if r['hidden'] != 'none']
        right = [final(r) == 'right' for r in effs]
        nulls = [final(r) == 'wrong' for r in mine if r['hidden'] == 'none']
        out.append(
            f'  {engine}: wrong name {rate(fin.count("wrong"), len(fin))} of sessions; nulls '
            f'named {rate(sum(nulls), len(nulls))}; '
            f'effects named right {rate(sum(right), len(effs))}'
        )
        for e in EFFECTS:
            got = [final(r) == 'right' for r in effs if r['hidden'] == e]
            if got:
                out.append(f'    {e}: {rate(sum(got), len(got))}')
    return out


def tally_files(paths: list[str]) -> int:
    """Per suite JSON: nulls named and effects right (with --detectable, split by whether
    plan calls the hidden magnitude detectable), after the deciding sessions too."""
    every: list[dict[str, Any]] = []
    for path in paths:
        rows = [r for r in json.loads(Path(path).read_text()) if 'error' not in r]
        every += rows
        print(f'{path}:')
        for engine in sorted({r['engine'] for r in rows}):
            mine = [r for r in rows if r['engine'] == engine]
            nulls = [final(r) for r in mine if r['hidden'] == 'none']
            print(
                f'  {engine} nulls: {nulls.count("wrong")} of {len(nulls)} named '
                f'({nulls.count("ambiguous")} ambiguous after the deciding sessions)'
            )
            effs = [r for r in mine if r['hidden'] != 'none']
            print(f'  {engine} effects: {tally(effs)}')
            if DETECTABLE is not None:
                at = [r for r in effs if is_detectable(r)]
                if engine == DETECTABLE_ENGINE:
                    print(f'  {engine} effects at magnitudes plan calls detectable: {tally(at)}')
    print('rates over all files (the loop: one session, then up to --decide proposed ones):')
    print('\n'.join(rates(every)))
    if len(paths) > 1:
        print('all:')
        effs = [r for r in every if r['hidden'] != 'none' and r['engine'] == 'core']
        print(f'  core effects: {tally(effs)}')
        if DETECTABLE is not None:
            at = [r for r in effs if is_detectable(r)]
            print(f'  core effects at magnitudes plan calls detectable: {tally(at)}')
            for e in EFFECTS:
                mine = [r for r in at if r['hidden'] == e]
                if mine:
                    print(f'    {e}: {tally(mine)}')
    return 0


def rescore(paths: list[str]) -> int:
    """Round 1 of each kept suite row judged again by the current rule."""
    import numpy as np
    from phrii_sim_node.gap import catalogue
    from phrii_sim_node.gap.fit import Fit
    from phrii_sim_node.gap.workflow import (
        Candidate,
        apply_gates,
        rival_explanations,
        rivals_of,
    )

    rows = [r for p in paths for r in json.loads(Path(p).read_text())]
    counts: dict[str, int] = {}
    print('| truth | hidden | seed | verdict (round 1) | named | best: why not |')
    print('|---|---|---|---|---|---|')
    for r in rows:
        if 'error' in r:
            continue
        cands = []
        for c in r['candidates']:
            if c['round'] != 1 or c['tempered_evidence'] is None:
                continue
            failed = 'fit failed' in c['not_named_because']
            fit = Fit((c['effect'],), [], {}, 0.0, 1, 1, np.zeros(3), np.zeros((3, 0)), np.zeros(0))
            fit.failed = failed
            k = Candidate(c['effect'], fit, c['delta_bic'], c['heldout_gain_se'], False)
            k.evidence, k.share = c['tempered_evidence'], c['share_of_misfit']
            k.share_disc = c.get('share_beyond_discrepancy') or 0.0
            k.heldout_evidence_disc = c['heldout_evidence_with_discrepancy']
            k.discrepancy_scale, k.inclusion = c['discrepancy_scale'], c['bootstrap_inclusion']
            k.misfit_p, k.at_bound = c.get('misfit_p', 0.0), c['at_bound']
            k.open_profile = c['open_profile']
            k.mimicked = catalogue.mimicked(c['effect'], c['params'])
            k.stats = c.get('chi2_statistics') or {}
            cands.append(k)
        cands.sort(key=lambda c: -c.evidence)
        apply_gates(cands)
        good = [c for c in cands if c.qualifies]
        name = good[0].effect if good else None
        # without the held-out residuals every rival within AMBIGUITY_BIC counts
        amb = bool(rival_explanations(cands)) or (
            bool(good) and bool(rivals_of(good[0], cands, np.zeros(0, dtype=np.int64)))
        )
        hidden = r['hidden']
        truth_eff = [] if hidden == 'none' else [hidden]
        verdict = 'ambiguous' if amb else judged([name] if name else [], truth_eff)
        key = f'{r["engine"]} {"null" if hidden == "none" else "effect"} {verdict}'
        counts[key] = counts.get(key, 0) + 1
        why = '; '.join(cands[0].reasons) if cands and not name else ''
        print(f'| {r["engine"]} | {hidden} | {r["seed"]} | {verdict} | {name or "-"} | {why} |')
    print()
    for k in sorted(counts):
        print(f'{k}: {counts[k]}')
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--nulls', type=int, default=5, help='null sessions per engine')
    ap.add_argument('--base', type=int, default=100)
    ap.add_argument('--protocol', default='short')
    ap.add_argument('--parallel', type=int, default=2)
    ap.add_argument('--only', choices=('null', 'effects'))
    ap.add_argument('--json')
    ap.add_argument('--keep', help='keep the sessions here (and re-use those kept)')
    ap.add_argument('--jobs', type=int, default=1, help='--jobs of each run')
    ap.add_argument(
        '--sensitivity',
        action='store_true',
        help='runs as phrii-gap run runs by default: names rechecked on wider priors and the '
        'anatomy off by its error (else --no-sensitivity, faster)',
    )
    ap.add_argument('--rescore', nargs='+', help='re-apply the rule to these suite JSONs')
    ap.add_argument('--tally', nargs='+', help='count the outcomes kept in these suite JSONs')
    ap.add_argument('--model', help='analysis network YAML (default: the shipped one)')
    ap.add_argument(
        '--anatomy-sd',
        type=float,
        nargs=2,
        metavar=('CENTRE_M', 'SCALE'),
        help="run each session with the subject's measured anatomy, measured with this error",
    )
    ap.add_argument(
        '--fat-sd',
        type=float,
        help='with --anatomy-sd: the dorsal fat layer measured too, with this relative sd',
    )
    ap.add_argument(
        '--layers-sd',
        type=float,
        help='with --anatomy-sd: every tissue layer measured too, with this relative sd',
    )
    ap.add_argument('--engine', choices=('core', 'winkler'), help='one kind of truth only')
    ap.add_argument(
        '--hide',
        metavar='EFFECT.PARAM=VALUE',
        help='instead of the suite: this effect at this magnitude on --hands hands '
        '(seeds --base..; one parameter, the others drawn)',
    )
    ap.add_argument('--hands', type=int, default=5, help='hands for --hide')
    ap.add_argument(
        '--detectable',
        metavar='POWER_JSON',
        help='hide each effect at a magnitude plan --subjects (its power.json) calls '
        'detectable on other hands; the rest as drawn, and marked so',
    )
    ap.add_argument(
        '--decide',
        type=int,
        default=0,
        metavar='K',
        help='after an ambiguous outcome, write the proposed experiment on the same truth and '
        'analyse the sessions together, up to K times',
    )
    args = ap.parse_args()
    global KEEP, JOBS, MODEL, PARAM, ANATOMY_SD, DECIDE, DETECTABLE, SENSITIVITY, FAT_SD, LAYERS_SD
    DETECTABLE = detectable_ranges(Path(args.detectable)) if args.detectable else None
    if args.rescore:
        return rescore(args.rescore)
    if args.tally:
        return tally_files(args.tally)
    DECIDE = args.decide
    SENSITIVITY = args.sensitivity
    FAT_SD = args.fat_sd
    LAYERS_SD = args.layers_sd
    ANATOMY_SD = tuple(args.anatomy_sd) if args.anatomy_sd else None
    KEEP = Path(args.keep) if args.keep else None
    JOBS = args.jobs
    MODEL = ['--model', str(Path(args.model).resolve())] if args.model else []
    jobs: list[tuple[str, str, int]] = []
    if args.hide:
        effect = args.hide.split('.', 1)[0]
        if effect not in EFFECTS or '=' not in args.hide:
            ap.error(f'--hide {args.hide}: EFFECT.PARAM=VALUE with EFFECT one of {EFFECTS}')
        PARAM = ['--param', args.hide]
        engine = args.engine or 'core'
        jobs = [(effect, engine, args.base + k) for k in range(args.hands)]
    for e_i, engine in enumerate(() if args.hide else ('core', 'winkler')):
        if args.engine and engine != args.engine:
            continue
        if args.only != 'effects':
            jobs += [('none', engine, args.base + 100 * e_i + k) for k in range(args.nulls)]
        if args.only != 'null':
            jobs += [(eff, engine, args.base + 50 + 100 * e_i + k) for k, eff in enumerate(EFFECTS)]
    with tempfile.TemporaryDirectory(prefix='gap_suite_') as d:
        tmp = Path(d)
        with ThreadPoolExecutor(args.parallel) as pool:
            rows = list(pool.map(lambda j: one(tmp, j[1], j[0], j[2], args.protocol), jobs))
    print('| truth | hidden | seed | outcome | named | held-out rmse | run [s] |')
    print('|---|---|---|---|---|---|---|')
    for r in rows:
        if 'error' in r:
            print(f'| {r["name"]} | error: {r["error"]} |')
            continue
        print(
            f'| {r["engine"]} | {r["hidden"]} | {r["seed"]} | {r["outcome"]} | '
            f'{", ".join(r["named"] + r["ambiguous"]) or "-"} | '
            f'{r["baseline_heldout"]:.2f} -> {r["after_heldout"]:.2f} | {r["wall_s"]:.0f} |'
        )
    ok = [r for r in rows if 'error' not in r]
    nulls = [r for r in ok if r['hidden'] == 'none']
    effs = [r for r in ok if r['hidden'] != 'none']
    print(
        f'\nnull: {sum(r["verdict"] == "wrong" for r in nulls)} of {len(nulls)} named an effect; '
        f'effects: {sum(r["verdict"] == "right" for r in effs)} of {len(effs)} right, '
        f'{sum(r["verdict"] == "wrong" for r in effs)} wrong, '
        f'{sum(r["verdict"] == "missed" for r in effs)} not named; '
        f'{len(rows) - len(ok)} errors'
    )
    if DETECTABLE is not None:
        at = [r for r in effs if r['detectable']]
        print(f'at magnitudes plan calls detectable: {tally(at)}')
        print(
            f'at magnitudes it does not (as drawn): '
            f'{tally([r for r in effs if r["detectable"] is False])}'
        )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
