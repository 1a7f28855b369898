"""Synthetic sessions with hidden effects (SYNTHETIC DATA, not measurements).

A truth model is the baseline network with the hidden effects switched on and its
uncertain parameters (the ``priors:`` of the config) drawn inside their ranges. The
core's quasi-static path solves it at the motion-capture instants; the poses are
written as a hand body at an arbitrary world pose and an attachment body whose marker
frame is offset from the plate (an unknown calibration), with white noise, a
correlated marker jitter, rare marker spikes and a clock offset between mocap and
controller. The effect's name and parameters go only into TRUTH.yaml.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.anatomy import Anatomy, centres
from ..core.errors import ConfigError
from ..core.model import compile_model
from ..core.network import EFFECTS, Network, Prior
from ..io import session as ses
from ..io.yamlio import dump_yaml, load_yaml, write_text_atomic
from . import catalogue
from .errors import GapConfigError
from .runner import TURN_LIMIT_RAD, outputs_of, solve_sequence, turned_over
from .truth.winkler import WinklerTruth

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SynthOptions:
    """Noise and timing of a synthetic session (SI units)."""

    mocap_rate_hz: float = 100.0
    torque_rate_hz: float = 1000.0
    tension_rate_hz: float = 100.0
    rotation_noise_rad: float = 0.002  # relative pose, per sample
    position_noise_m: float = 0.0002
    jitter_fraction: float = 0.5  # correlated marker jitter, as a fraction of the noise
    jitter_tau_s: float = 0.02
    spike_rate: float = 0.003  # fraction of attachment samples with a marker spike
    time_offset_s: tuple[float, float] = (0.004, 0.012)  # |offset| drawn in this range
    torque_noise_n_m: float = 5e-4
    prior_spread: float = 0.6  # priors drawn within this fraction of their range (log)
    perturb_priors: bool = True


def protocol_named(spec: str) -> ses.Protocol:
    """'maestro' (paper Experiment 1), 'full' (136 s, four pretension blocks), 'short' (a
    small session for tests), 'low' ('short' at 0.5, 2 and 8 N: a block where the tissue
    stays below stiffening's onset strain), 'tiny' (half of 'short', at 5 N), 'steps'
    ('short' without its ramps), 'single' (extension steps at one pretension), or a YAML
    file {segments: [...]}."""
    if spec == 'maestro':
        return ses.maestro_protocol()
    if spec == 'short':
        return ses.maestro_protocol(pretensions=(3.0, 8.0), torques=(0.25, 0.5), hold=0.8, ramp=1.0)
    if spec == 'low':
        return ses.maestro_protocol(
            pretensions=(0.5, 2.0, 8.0), torques=(0.25, 0.5), hold=0.8, ramp=1.0
        )
    if spec == 'full':
        # the 136 s session: four pretension blocks of steps both ways, a ramp
        return ses.maestro_protocol(pretensions=(2.0, 4.0, 6.0, 8.0), hold=2.0, ramp=4.0)
    if spec == 'tiny':
        return ses.maestro_protocol(pretensions=(5.0,), torques=(0.25, 0.5), hold=0.8, ramp=1.0)
    if spec == 'steps':
        full = ses.maestro_protocol(pretensions=(3.0, 8.0), torques=(0.25, 0.5), hold=0.8)
        return ses.Protocol(tuple(s for s in full.segments if s.kind == 'step'))
    if spec == 'single':
        segs = [ses.Segment('step', 0.0, 1.0, 5.0)]
        for tq in (0.1, 0.2, 0.3, 0.4, 0.5, 0.3, 0.1):
            segs += [ses.Segment('step', tq, 1.0, 5.0), ses.Segment('step', 0.0, 0.6, 5.0)]
        return ses.Protocol(tuple(segs))
    p = Path(spec)
    if not p.is_file():
        msg = f'protocol "{spec}": not maestro|full|short|low|tiny|steps|single and no such file'
        raise GapConfigError(msg)
    try:
        doc = load_yaml(p.read_text())
        return ses.protocol_from_dict(doc)
    except (ConfigError, OSError, AttributeError, TypeError) as err:
        msg = f'protocol file {p}: {err}'
        raise GapConfigError(msg) from err
    except Exception as err:  # yaml scanner errors
        msg = f'protocol file {p} is not valid YAML: {err}'
        raise GapConfigError(msg) from err


def draw_effect(name: str, rng: np.random.Generator, given: dict[str, float]) -> dict[str, float]:
    """Parameters of a hidden effect: ``given`` ones, the rest drawn from SYNTH_RANGES."""
    if name not in EFFECTS:
        msg = f'unknown effect "{name}" (catalogue: {sorted(EFFECTS)})'
        raise GapConfigError(msg)
    out = {}
    for p, (lo, hi) in catalogue.SYNTH_RANGES[name].items():
        out[p] = (
            float(given[p])
            if p in given
            else float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
        )
    unknown = set(given) - set(out)
    if unknown:
        msg = f'effect {name} has no parameter(s) {sorted(unknown)} (has {sorted(out)})'
        raise GapConfigError(msg)
    return out


def draw_priors(net: Network, rng: np.random.Generator, spread: float) -> dict[str, float]:
    """Truth values of the baseline's uncertain multipliers, inside their prior ranges."""
    out = {}
    for pr in net.priors:
        v = float(rng.uniform(*pr.span(spread)))  # a placement uniform in m, a scale in log
        out[pr.path] = v if pr.additive else float(math.exp(v))
    return out


def _quat_z(angle: FloatArray, tilt: FloatArray | None = None) -> FloatArray:
    """Quaternions (m, 4) xyzw of rotations about z (with a small tilt about x if given)."""
    qz = np.stack(
        [np.zeros_like(angle), np.zeros_like(angle), np.sin(angle / 2), np.cos(angle / 2)], axis=1
    )
    if tilt is None:
        return qz
    qx = np.stack(
        [np.sin(tilt / 2), np.zeros_like(tilt), np.zeros_like(tilt), np.cos(tilt / 2)], axis=1
    )
    x1, y1, z1, w1 = qz.T
    x2, y2, z2, w2 = qx.T
    return np.stack(
        [
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        ],
        axis=1,
    )


def _jitter(rng: np.random.Generator, n: int, dt: float, tau: float, sd: float) -> FloatArray:
    a = math.exp(-dt / tau)
    w = rng.normal(0.0, sd * math.sqrt(1 - a * a), n)
    out = np.empty(n)
    acc = rng.normal(0.0, sd)
    for i in range(n):
        acc = a * acc + w[i]
        out[i] = acc
    return out


#: what an experimenter does not measure on a hand, declared beside the measured anatomy
#: (round figures, one multiplier each: the truth's subjects vary each layer on its own,
#: subcutaneous up to 0.6-1.5; docs/gap.md, "The subject's anatomy")
UNMEASURED = (
    Prior(
        'tissue_thickness',
        'sites.*.thickness_scale',
        1.0,
        0.7,
        1.4,
        'dorsal tissue thickness between adults, not measured (+-30-40%; docs/gap.md)',
    ),
    Prior(
        'linkage_stiffness',
        'bushings.*.stiffness_scale',
        1.0,
        0.7,
        1.4,
        'linkage and mount compliance, an estimate (+-40%)',
    ),
)


def measured_anatomy(
    truth: Network,
    hand_scale: float,
    seed: int,
    sd_centre_m: float,
    sd_scale: float,
    layers: dict[str, float] | None = None,
    sd_layer: float = 0.0,
) -> Anatomy:
    """What an experimenter would measure on a synthetic subject: the hand scale and the
    groups' centres of its truth network, each with a Gaussian measurement error of the
    given sd, drawn from a stream of its own (``seed``: the session's; the session does
    not change), and what they would declare unmeasured (:data:`UNMEASURED`). With
    ``layers`` ({material: true thickness over the network's}), those layers measured
    too, with relative sd ``sd_layer`` (a stream of their own: the rest is unchanged)."""
    sds = (sd_centre_m, sd_scale, sd_layer)
    if not all(math.isfinite(v) and v >= 0 for v in sds):
        msg = (
            f'anatomy measurement sd {sd_centre_m} m, {sd_scale}, {sd_layer}: '
            'expected finite numbers >= 0'
        )
        raise ConfigError(msg)
    rng = np.random.default_rng([seed, 5])
    hand = hand_scale * (1.0 + sd_scale * float(rng.standard_normal()))
    cm = {g: c + sd_centre_m * float(rng.standard_normal()) for g, c in centres(truth).items()}
    lrng = np.random.default_rng([seed, 6])
    measured = {
        m: v * (1.0 + sd_layer * float(lrng.standard_normal())) for m, v in (layers or {}).items()
    }
    return Anatomy(
        hand,
        cm,
        sd_scale,
        sd_centre_m,
        synthetic=True,
        note="SYNTHETIC: the synthetic subject's geometry plus measurement error (phrii-gap synth)",
        priors=UNMEASURED,
        layers=measured,
        sd_layer=sd_layer if measured else 0.0,
    )


#: the material of the dorsal fat layer, whose thickness ``synth --fat-sd`` measures
FAT = 'subcutaneous_compression'
#: the tissue layers ``synth --layers-sd`` measures, by the subject's draw of each
TISSUE = {
    'skin_compression': 'skin_thickness',
    FAT: 'subcutaneous_thickness',
    'palmar_pad_compression': 'palmar_thickness',
}


def subject_anatomy(
    truth: Network,
    subj: dict[str, Any] | None,
    seed: int,
    sd_centre_m: float,
    sd_scale: float,
    sd_fat: float | None = None,
    sd_layers: float | None = None,
) -> Anatomy:
    """:func:`measured_anatomy` of a synthetic subject (``subj``: its draw; None: the
    shipped hand) at its hand scale; with ``sd_fat``, its dorsal fat layer measured too;
    with ``sd_layers``, every tissue layer (:data:`TISSUE`; as by ultrasound)."""
    if sd_fat is not None and sd_layers is not None:
        msg = 'the fat layer (--fat-sd) or every tissue layer (--layers-sd), not both'
        raise ConfigError(msg)
    scale = float(subj['hand_size']) if subj else 1.0
    which = [FAT] if sd_fat is not None else list(TISSUE) if sd_layers is not None else []
    layers = {m: float(subj[TISSUE[m]]) if subj else 1.0 for m in which} or None
    sd = sd_fat if sd_fat is not None else sd_layers
    return measured_anatomy(truth, scale, seed, sd_centre_m, sd_scale, layers, sd or 0.0)


def truth_of(net: Network, path: Path) -> tuple[dict[str, dict[str, float]], dict[str, float]]:
    """The hidden effects and the priors of an earlier synthetic session's TRUTH.yaml (the
    same subject in a new session)."""
    try:
        doc = load_yaml(path.read_text())
        effects = {
            str(e): {str(p): float(v) for p, v in ps.items()} for e, ps in doc['effects'].items()
        }
        priors = {str(p): float(v) for p, v in doc['priors'].items()}
    except (OSError, KeyError, AttributeError, TypeError, ValueError) as err:
        msg = f'truth file {path}: needs effects and priors ({err})'
        raise GapConfigError(msg) from err
    known = {pr.path for pr in net.priors}
    if set(priors) - known:
        msg = f'truth file {path}: priors {sorted(set(priors) - known)} not in the model'
        raise GapConfigError(msg)
    for e, ps in effects.items():
        if e not in EFFECTS or set(ps) != set(EFFECTS[e]):
            msg = f'truth file {path}: effect {e} with parameters {sorted(ps)} not in the catalogue'
            raise GapConfigError(msg)
    return effects, priors


def subject_of(path: Path) -> tuple[dict[str, Any] | None, str]:
    """The subject (or None: the shipped one) and the truth engine of a TRUTH.yaml."""
    try:
        doc = load_yaml(path.read_text())
        engine = str(doc.get('engine', 'core'))
        subj = doc.get('subject')
    except (OSError, AttributeError) as err:
        msg = f'truth file {path}: {err}'
        raise GapConfigError(msg) from err
    if engine not in ('core', 'winkler') or not (subj is None or isinstance(subj, dict)):
        msg = f'truth file {path}: engine core|winkler and a subject mapping'
        raise GapConfigError(msg)
    return subj, engine


@dataclass
class Synthetic:
    session: ses.Session
    truth: dict[str, Any] = field(default_factory=dict)


def synthesize(
    net: Network,
    effects: dict[str, dict[str, float]],
    protocol: ses.Protocol,
    rng: np.random.Generator,
    opts: SynthOptions = SynthOptions(),
    priors: dict[str, float] | None = None,
    winkler: dict[str, Any] | None = None,
) -> Synthetic:
    """A session of ``protocol`` from the truth model (see the module docstring); the
    truth's priors are ``priors`` when given (by path), else drawn. ``net`` may be another
    subject's network (:mod:`.truth.subject`); with ``winkler`` (a network document) the
    truth is :class:`.truth.winkler.WinklerTruth` instead of the core."""
    truth_net = net
    for name, params in effects.items():
        truth_net = catalogue.switched_on(truth_net, name, params)
    if priors is None:
        priors = draw_priors(net, rng, opts.prior_spread) if opts.perturb_priors else {}
    sched = ses.schedule(protocol, opts.torque_rate_hz, opts.tension_rate_hz)
    t_end = float(sched.t_torque[-1])
    dtm = 1.0 / opts.mocap_rate_hz
    t_true = rng.uniform(0.0, dtm) + np.arange(0.0, t_end - dtm, dtm)
    sign = 1.0 if rng.random() < 0.5 else -1.0
    offset = sign * float(rng.uniform(*opts.time_offset_s))
    if winkler is None:
        model = compile_model(truth_net, priors)
        _, u = ses.inputs_at(model.input_names, sched, model.default_inputs(), t_true)
        y = outputs_of(model, solve_sequence(model, t_true, u))  # plate relative to the bone
        # plate centroid at reference, in the bone frame
        ref = model.q_ref.reshape(-1, model.dim)[model.attachment_nodes[0]].mean(axis=0)
    else:
        truth_w = WinklerTruth(winkler, effects, priors)
        tq = np.interp(t_true, sched.t_torque, sched.torque)
        k = np.searchsorted(sched.t_tension, t_true, side='right') - 1
        pre = sched.tension[np.clip(k, 0, len(sched.t_tension) - 1), 0]
        y = truth_w.run(t_true, tq, pre)
        ref = truth_w.ref[0]
    over = turned_over(y)
    if over is not None:
        tq_o = float(np.interp(t_true[over], sched.t_torque, sched.torque))
        kt = max(int(np.searchsorted(sched.t_tension, t_true[over], side='right')) - 1, 0)
        hidden = ', '.join(f'{e} {ps}' for e, ps in effects.items())
        msg = (
            f'the truth turns the attachment over ({math.degrees(y[over, 0]):.0f} deg at '
            f't = {t_true[over]:.2f} s, torque {tq_o:.2f} N m, pretension '
            f'{sched.tension[kt, 0]:.1f} N; beyond '
            f'{math.degrees(TURN_LIMIT_RAD):.0f} deg the plate no longer lies on the hand): '
            + (f'{hidden} is too strong for this protocol' if hidden else 'no session')
        )
        raise GapConfigError(msg)
    m = len(t_true)
    # plus an unknown marker-frame offset
    cal_p = rng.uniform(-0.004, 0.004, 2)
    cal_th = float(rng.uniform(-0.03, 0.03))
    theta = y[:, 0]
    c, s = np.cos(theta), np.sin(theta)
    rel_p = (
        ref[None, :]
        + y[:, 1:]
        + np.stack([c * cal_p[0] - s * cal_p[1], s * cal_p[0] + c * cal_p[1]], axis=1)
    )
    rel_th = theta + cal_th
    # the braced hand sits at some world pose
    hand_p = np.array([0.31, 0.12, 0.85])
    hand_yaw = float(rng.uniform(-math.pi, math.pi))
    ch, sh = math.cos(hand_yaw), math.sin(hand_yaw)
    world_a = hand_p[None, :] + np.stack(
        [ch * rel_p[:, 0] - sh * rel_p[:, 1], sh * rel_p[:, 0] + ch * rel_p[:, 1], np.zeros(m)],
        axis=1,
    )
    sp = opts.position_noise_m / math.sqrt(2.0)
    sr = opts.rotation_noise_rad / math.sqrt(2.0)

    def noisy_pos(p: FloatArray) -> FloatArray:
        jit = np.stack(
            [_jitter(rng, m, dtm, opts.jitter_tau_s, opts.jitter_fraction * sp) for _ in range(3)],
            axis=1,
        )
        return p + rng.normal(0.0, sp, p.shape) + jit

    def noisy_rot(a: FloatArray) -> FloatArray:
        return (
            a
            + rng.normal(0.0, sr, m)
            + _jitter(rng, m, dtm, opts.jitter_tau_s, opts.jitter_fraction * sr)
        )

    hp = noisy_pos(np.repeat(hand_p[None, :], m, axis=0))
    hq = _quat_z(noisy_rot(np.full(m, hand_yaw)), rng.normal(0.0, sr, m))
    ap = noisy_pos(world_a)
    spikes = rng.random(m) < opts.spike_rate
    ap[spikes] += rng.normal(0.0, 20 * sp, (int(spikes.sum()), 3))
    aq = _quat_z(noisy_rot(hand_yaw + rel_th), rng.normal(0.0, sr, m))
    t_mocap = t_true + offset
    keep = t_mocap >= 0.0
    hand = ses.Mocap(t_mocap[keep], hp[keep], hq[keep])
    att = ses.Mocap(t_mocap[keep], ap[keep], aq[keep])
    sched.torque = sched.torque + rng.normal(0.0, opts.torque_noise_n_m, len(sched.torque))
    truth = {
        'synthetic': True,
        'effects': {k: {p: float(v) for p, v in ps.items()} for k, ps in effects.items()},
        'priors': priors,
        'time_offset_s': offset,
        'calibration': {'marker_offset_m': [float(x) for x in cal_p], 'rotation_rad': cal_th},
        'hand_yaw_rad': hand_yaw,
        'noise': {
            'rotation_rad': opts.rotation_noise_rad,
            'position_m': opts.position_noise_m,
            'jitter_fraction': opts.jitter_fraction,
            'spike_rate': opts.spike_rate,
        },
    }
    return Synthetic(ses.Session(sched, hand, att), truth)


def write_synthetic(
    syn: Synthetic,
    bag: str | Path,
    truth_path: str | Path,
    extra: dict[str, Any],
    storage: str = 'mcap',
) -> None:
    """Write the bag (no effect names in it) and then TRUTH.yaml."""
    ses.write_session_bag(bag, syn.session, storage=storage)
    write_text_atomic(truth_path, dump_yaml({**syn.truth, **extra}))
