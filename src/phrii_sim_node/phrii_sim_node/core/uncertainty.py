"""Uncertainty of an estimate, propagated to first order through the equilibrium.

Each uncertain quantity is a :class:`Source`: one coordinate ``z ~ N(0, sigma^2)``, either
the log of a multiplier (a modulus or stiffness scale, an effect parameter with a
log-symmetric interval) or an additive offset (an input, in its unit). Sources are
independent. At an equilibrium ``x = (q, lambda)`` of the KKT system ``r(x; z) = 0``
(``solvers._newton``), with the contacts' active set as solved,

    dx/dz = -A^-1 dr/dz,   A = [[K + sum lambda d2phi, J^T], [J, 0]]

and each output ``y`` (attachment pose, per-site normal force and pressure) moves by
``dy/dz = dy/dq dq/dz + dy/dz|q``. ``dr/dz`` and ``dy/dz|q`` are forward differences in
``z`` (step ``1e-3 sigma``) of the model's own force evaluation, ``dy/dq`` differences in
``q``, so every law is differentiated as written once (one engine); on the compiled
backend a refresh is one call into C (``kernel.sensitivities``), the numpy path here its
definition. With ``G = dy/dz diag(sigma)`` the
output covariance is ``G G^T`` and the standard deviations its row norms.

First order fails where the active set can change under the spread: a site whose
compression is within a few sigma of the contact onset (it may lift off or come back),
a site whose tangential force is within a few sigma of its friction bound (it may start
or stop slipping), and the peak pressure where two sites' pressures are within a few
sigma of each other (the max switches site). :class:`Propagator` flags those.

The live node builds one :class:`Propagator` per model and calls :meth:`Propagator.update`
per input; sensitivities are refreshed only when a site coordinate leaves its range
(``Propagator._box``) or the contact states change, and reused in between.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import Enum, IntEnum
from functools import cached_property

import numpy as np
from numpy.typing import NDArray
from scipy.special import erfc

from .backend import Backend
from .calibration import dorsal_tissue_modulus, overrides_from_map
from .errors import ConfigError, InputError, SolverError
from .kernel import layout as kernel_layout
from .kernel import sensitivities as kernel_sensitivities
from .kernel import sensitivity_input as kernel_input
from .kernel import uncertainty_check as kernel_check
from .model import Forces, Model, Prepared, compile_model, contact_states
from .network import Network
from .outputs import Estimate, _attachments, _attachments_2d, estimate
from .solvers import (
    Equilibrium,
    _static_inputs,
    constraints,
    forces,
    kkt_matrix,
    prepare,
    relax_factor,
    solve_steady,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
Overrides = Callable[[float], dict[str, float]]

#: z = ln(multiplier) of a range [lower, upper] read as nominal * exp(+-2 sigma)
RANGE_SIGMAS = 2.0
#: half-width of a 95% interval in sigma (normal)
CI95_SIGMAS = 1.959963984540054
#: finite-difference step in z, as a fraction of the source's sigma
FD_FRACTION = 1e-3
#: the site nodes' step for the site outputs' position derivatives [m] (far inside the
#: curves' smoothing bands, far above round-off)
Q_STEP_M = 1e-8
#: breakpoints within this many sd of a site coordinate are checked (Propagator._kink_ratios)
KINK_SIGMAS = 2.0
#: a site whose nearest breakpoint widens a published std by more than this is flagged
KINK_RATIO = 1.25
#: the nonlinearity check solves each source at z = -+CHECK_SIGMAS sd (the band's edge)
CHECK_SIGMAS = 2.0
#: an output is beyond first order where the skewness of its three-point response
#: (Propagator.nonlinear_sources) exceeds this, or that response's std differs from first
#: order's by more than the factor SPREAD_FACTOR; calibrated on loads -1, -0.75, ... 0.8 N m
#: of the Maestro network (docs/uncertainty.md), checked on others
SKEW_MAX = 0.25
SPREAD_FACTOR = 1.15
#: how far a site coordinate may move inside a breakpoint's smoothing band before the
#: sensitivities are refreshed, as a fraction of the band's half-width
BAND_FRACTION = 1.0


class SourceKind(Enum):
    MAP = 'map'  # the stiffness map that calibrates the dorsal tissue
    PRIOR = 'prior'  # the network's priors: section
    EFFECT = 'effect'  # an augmented effect's fitted parameter (gap run, ci95)
    INPUT = 'input'  # noise of a measured input (torque, strap tension)


@dataclass(frozen=True)
class Source:
    """One independent uncertain quantity, ``z ~ N(0, sigma^2)``.

    Exactly one of ``overrides`` (z -> multiplicative ``compile_model`` overrides, on top of
    the base overrides), ``effect`` ((effect, parameter): the parameter is
    ``value * exp(z)`` if ``log`` else ``value + z``) or ``input`` (a model input name,
    offset by z in its unit) says what z moves.
    """

    name: str
    kind: SourceKind
    sigma: float  # std of z: [1] for log coordinates, else the unit of the quantity
    overrides: Overrides | None = field(default=None, compare=False)
    effect: tuple[str, str] | None = None
    log: bool = True
    input: str | None = None
    note: str = ''  # the distribution, in words (what the docs and the message say)


@dataclass(frozen=True)
class Sources:
    """The active sources and the overrides the nominal model was compiled with."""

    sources: tuple[Source, ...]
    base_overrides: dict[str, float] = field(default_factory=dict)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.sources)


@dataclass(frozen=True)
class MapSpread:
    """What a stiffness map says of the dorsal stiffness: the mean over points and its
    standard error [N/m] (from :func:`phrii_sim_node.io.stiffness_map.read_map_spread`)."""

    k_mean_n_per_m: float
    k_sem_n_per_m: float
    n_points: int


@dataclass(frozen=True)
class Settings:
    """Which sources are on. ``map`` None: no map calibrates the model."""

    priors: bool = True
    effects: bool = True
    map: MapSpread | None = None
    torque_std_nm: float = 0.0  # [N m] per moment input
    tension_std_n: float = 0.0  # [N] per strap pretension input


def _scale(paths: tuple[str, ...]) -> Overrides:
    return lambda z: dict.fromkeys(paths, math.exp(z))


def map_source(net: Network, spread: MapSpread) -> tuple[Source, dict[str, float]]:
    """The dorsal tissue's modulus scale as log-normal, and the calibration overrides.

    ``calibration.overrides_from_map`` sets the dorsal tissue from the map's mean; the
    uncertainty of that mean is its standard error ``s / sqrt(n_points)`` (the spread
    between points, which already holds each point's repetition noise), so the scale is
    ``exp(z)`` with ``sigma = sqrt(ln(1 + (sem / mean)^2))`` (log-normal of that
    coefficient of variation; the scale is linear in k).
    """
    if not (spread.k_mean_n_per_m > 0.0 and spread.k_sem_n_per_m >= 0.0):
        msg = f'stiffness map spread: mean {spread.k_mean_n_per_m} N/m, sem {spread.k_sem_n_per_m}'
        raise ConfigError(msg)
    base = overrides_from_map(net, spread.k_mean_n_per_m)
    cv = spread.k_sem_n_per_m / spread.k_mean_n_per_m
    sigma = math.sqrt(math.log1p(cv * cv))
    _, mats = dorsal_tissue_modulus(net)
    paths = tuple(f'materials.{m}.modulus_scale' for m in sorted(mats))
    note = (
        f'log-normal dorsal modulus scale, sigma_ln {sigma:.4f} (map mean '
        f'{spread.k_mean_n_per_m:.0f} N/m, sem {spread.k_sem_n_per_m:.0f} N/m, '
        f'{spread.n_points} points)'
    )
    return Source('map:k_dorsum', SourceKind.MAP, sigma, _scale(paths), note=note), base


def prior_sources(net: Network, skip: set[str] | None = None) -> list[Source]:
    """Each prior as log-normal about its nominal, its range ``[lower, upper]`` read as
    ``+-2 sigma`` in log (sigma = ln(upper / lower) / 4); priors on ``skip`` paths and
    placements (``attachments.*.shift_m``) left out."""
    out = []
    for pr in net.priors:
        if skip and pr.path in skip:
            continue
        if pr.additive:
            # a placement moves the plate's reference pose, which the first-order outputs
            # take as fixed (dy/dz|q of the poses is zero): left to the gap fit
            continue
        sigma = (math.log(pr.upper) - math.log(pr.lower)) / (2.0 * RANGE_SIGMAS)
        note = f'log-normal about {pr.nominal:g}, [{pr.lower:g}, {pr.upper:g}] as +-2 sigma'
        out.append(
            Source(f'prior:{pr.name}', SourceKind.PRIOR, sigma, _scale((pr.path,)), note=note)
        )
    return out


def effect_sources(net: Network) -> list[Source]:
    """Each enabled effect's parameter with a ``ci95``: normal in log where the interval is
    symmetric about the value in log (the gap fit's log-transformed parameters), else
    normal; sigma = half the interval / 1.96."""
    out = []
    for name, eff in sorted(net.effects.items()):
        if not eff.enabled:
            continue
        for p, (lo, hi) in sorted(eff.ci95.items()):
            v = eff.params[p]
            if not lo <= v <= hi or hi <= lo:
                msg = f'effects.{name}.ci95.{p}: [{lo}, {hi}] does not bracket the value {v}'
                raise ConfigError(msg)
            log = lo > 0.0 and abs(math.sqrt(lo * hi) - v) <= abs(0.5 * (lo + hi) - v)
            half = (math.log(hi / lo) if log else hi - lo) / 2.0
            kind = 'log-normal' if log else 'normal'
            out.append(
                Source(
                    f'effect:{name}.{p}',
                    SourceKind.EFFECT,
                    half / CI95_SIGMAS,
                    effect=(name, p),
                    log=log,
                    note=f'{kind} with the 95% interval [{lo:g}, {hi:g}]',
                )
            )
    return out


def input_sources(model: Model, torque_std_nm: float, tension_std_n: float) -> list[Source]:
    """Independent normal noise on each moment input [N m] and strap pretension [N]."""
    out = []
    for std, names, unit in (
        (torque_std_nm, sorted({model.input_names[i] for i in model.moment_input}), 'N m'),
        (tension_std_n, [f'pretension:{s}' for s in model.strap_names], 'N'),
    ):
        if not (math.isfinite(std) and std >= 0.0):
            msg = f'input noise std must be finite and >= 0, got {std} {unit}'
            raise ConfigError(msg)
        if std > 0.0:
            for n in names:
                note = f'normal, std {std:g} {unit}'
                out.append(Source(f'input:{n}', SourceKind.INPUT, std, input=n, note=note))
    return out


def nominal_overrides(net: Network, k_dorsum_n_per_m: float | None = None) -> dict[str, float]:
    """``compile_model`` overrides of the nominal model: each prior's ``nominal`` on its
    path (multipliers; a placement prior, additive, is left to the gap fit), and with a
    map's mean stiffness ``k_dorsum`` [N/m] its calibration, which replaces the priors
    on the same paths (``calibration.overrides_from_map``)."""
    out = {pr.path: pr.nominal for pr in net.priors if not pr.additive and pr.nominal != 1.0}
    if k_dorsum_n_per_m is not None:
        out.update(overrides_from_map(net, k_dorsum_n_per_m))
    return out


def build_sources(model: Model, settings: Settings) -> Sources:
    """The sources ``settings`` turns on for ``model`` (whose network is read). A map
    source replaces priors on the same paths (the map measures what they guess). The
    model must be compiled with :func:`nominal_overrides` (``Sources.base_overrides``)."""
    net = model.network
    out: list[Source] = []
    skip: set[str] = set()
    if settings.map is not None:
        src, calib = map_source(net, settings.map)
        out.append(src)
        skip = set(calib)
    base = nominal_overrides(net, None if settings.map is None else settings.map.k_mean_n_per_m)
    if settings.priors:
        out += prior_sources(net, skip)
    if settings.effects:
        out += effect_sources(net)
    out += input_sources(model, settings.torque_std_nm, settings.tension_std_n)
    return Sources(tuple(out), base)


# ------------------------------------------------------------------ results


class FirstOrder(IntEnum):
    """Whether first order holds at a site under the spread (per site)."""

    TRUSTED = 0
    CONTACT_TRANSITION = 1  # compression within a few sigma of the contact onset
    SLIP_TRANSITION = 2  # tangential force within a few sigma of the friction bound
    CURVE_KINK = 3  # a breakpoint of its curves near enough to widen a published std


_CONTACT, _SLIP = int(FirstOrder.CONTACT_TRANSITION), int(FirstOrder.SLIP_TRANSITION)
_KINK = int(FirstOrder.CURVE_KINK)
#: a site's flag as it is named in :attr:`Uncertainty.untrusted_because`
_SITE_REASON = {int(f): f.name.lower() for f in FirstOrder if f is not FirstOrder.TRUSTED}


@dataclass(frozen=True)
class Uncertainty:
    """Standard deviations of one estimate's outputs (shapes as :class:`Estimate`)."""

    translation_std: FloatArray  # (A, 3) [m]
    rotation_std: FloatArray  # (A, 3) [rad]
    normal_force_std: FloatArray  # (U,) [N]
    pressure_std: FloatArray  # (U,) [Pa]
    peak_pressure_std: float  # [Pa]
    site_first_order: NDArray[np.int64]  # (U,) FirstOrder per site
    peak_ambiguous: bool  # the two highest pressures are within a few sigma
    sources: tuple[str, ...]  # the sources used
    # how the sources' responses over +-CHECK_SIGMAS sd depart from first order, at the
    # sensitivities in use (Propagator.departures): 'skewed:<source>', 'spread:<source>',
    # 'solve_failed:<source>'
    departures: tuple[str, ...] = ()
    checked: bool = True  # that check ran for the sensitivities in use (False: not yet)
    site_names: tuple[str, ...] = ()  # (U,) the sites' names, for untrusted_because

    @property
    def nonlinear(self) -> tuple[str, ...]:
        """The sources named in :attr:`departures` (one-sided, skewed or failed)."""
        return _departed(self.departures)

    @cached_property
    def untrusted_because(self) -> tuple[str, ...]:
        """Why first order is not trusted here, one entry per reason (empty: trusted), in
        this order: ``check_pending`` (the three-point check has not run yet for the
        sensitivities in use); per nonlinear source, as :attr:`departures`;
        ``<flag>:<site>`` per flagged site, ``<flag>`` a :class:`FirstOrder` name in lower
        case (``contact_transition``, ``slip_transition``, ``curve_kink``);
        ``peak_ambiguous``."""
        out = [] if self.checked else ['check_pending']
        out += self.departures
        for i in np.flatnonzero(self.site_first_order).tolist():
            name = self.site_names[i] if i < len(self.site_names) else str(i)
            out.append(f'{_SITE_REASON[int(self.site_first_order[i])]}:{name}')
        if self.peak_ambiguous:
            out.append('peak_ambiguous')
        return tuple(out)

    @property
    def trusted(self) -> bool:
        """First order holds for this estimate: no site near a transition, a clear peak,
        and every source's response out to +-CHECK_SIGMAS sd checked and found linear
        (:attr:`untrusted_because` empty)."""
        return not self.untrusted_because


@dataclass(frozen=True)
class Sensitivity:
    """Output sensitivities at one operating point, per sigma of each source.

    ``G`` rows: translation (A*3) [m], rotation (A*3) [rad], normal force (U) [N],
    compression (U) [m], friction margin ``mu fn - |f_trial|`` (U) [N], tangential
    displacement less slip (U * (d - 1), site-major) [m]; columns: sources.
    """

    G: FloatArray  # (n_y, n_src), output units per sigma
    q: FloatArray  # (N,) the operating point [m]
    state: tuple[int, ...]  # contact states there
    n_att: int
    n_sites: int
    # (U,) per site: the std across its curves' nearest breakpoints over first order
    kink_ratio: FloatArray | None = field(default=None, compare=False)

    def rows(self, what: str) -> FloatArray:
        """The rows of one output block (see the class docstring)."""
        a3, u = 3 * self.n_att, self.n_sites
        edges = {
            'translation': (0, a3),
            'rotation': (a3, 2 * a3),
            'normal_force': (2 * a3, 2 * a3 + u),
            'compression': (2 * a3 + u, 2 * a3 + 2 * u),
            'friction_margin': (2 * a3 + 2 * u, 2 * a3 + 3 * u),
            'tangential': (2 * a3 + 3 * u, len(self.G)),
        }
        lo, hi = edges[what]
        return self.G[lo:hi]

    def covariance(self, what: str) -> FloatArray:
        """Covariance of one output block (first order), in its units squared."""
        g = self.rows(what)
        return np.asarray(g @ g.T)

    def std(self, what: str) -> FloatArray:
        return np.asarray(np.sqrt((self.rows(what) ** 2).sum(axis=1)))


# ------------------------------------------------------------------ propagation


@dataclass
class _Check:
    """A nonlinearity check under way (:meth:`Propagator.check_step`): the operating point
    and its published outputs, first order's rows and floors (:meth:`Propagator.responses`),
    and the responses of the sources done so far (``failed`` has one entry per source
    done, in source order)."""

    eq: Equilibrium
    dt: float | None
    y0: FloatArray  # (n_pub,) the published outputs at eq
    g: FloatArray  # (n_pub, n_src) first order, per sigma
    floor: FloatArray  # (n_pub,)
    a: FloatArray  # (n_pub, n_src)
    b: FloatArray  # (n_pub, n_src)
    failed: list[bool] = field(default_factory=list)


def _same_compiled(a: Model, b: Model) -> bool:
    fields = ('nx', 'ndk', 'tx', 'tdk', 'tk0', 'seg_k', 'bush_k', 'mu', 'km', 'q_ref')
    return all(
        getattr(a, f).shape == getattr(b, f).shape
        and np.allclose(getattr(a, f), getattr(b, f), rtol=1e-12, atol=0.0)
        for f in fields
    )


class Propagator:
    """First-order uncertainty of a model's estimates under ``sources``.

    Build once per model; call :meth:`update` per input. The cached sensitivities are
    refreshed when a site's contact state changes, when a site's compression or
    tangential displacement crosses a breakpoint of its piecewise-linear curve (the
    stiffness, and with it every sensitivity, changes there by up to several times), or
    when one of them moved more than ``refresh_m`` [m] since the refresh (geometry, the
    smoothing bands). ``flag_sigmas``: how many sigma from a transition a site is flagged.
    """

    def __init__(
        self,
        model: Model,
        sources: Sources,
        *,
        refresh_m: float = 2e-4,
        flag_sigmas: float = 3.0,
        check: bool = True,
        defer_check: bool = False,
    ) -> None:
        if not (refresh_m >= 0.0 and flag_sigmas > 0.0):
            msg = f'refresh_m {refresh_m} must be >= 0 and flag_sigmas {flag_sigmas} > 0'
            raise ConfigError(msg)
        self.model = model
        self.sources = sources
        self.refresh_m = refresh_m
        self.flag_sigmas = flag_sigmas
        net = model.network
        base = dict(sources.base_overrides)
        backend = model.backend
        nominal = compile_model(net, base, backend)
        if not _same_compiled(nominal, model):
            msg = (
                "the model was not compiled with the sources' base overrides "
                f'{base}: compile it with them (e.g. the map calibration)'
            )
            raise ConfigError(msg)
        # per source: the model at z = +h (None: the nominal model, an input moves)
        self._models: list[Model | None] = []
        self._steps: list[float] = []
        for s in sources.sources:
            h = FD_FRACTION * s.sigma
            if not (math.isfinite(s.sigma) and s.sigma > 0.0):
                msg = f'source {s.name}: sigma must be finite and positive, got {s.sigma}'
                raise ConfigError(msg)
            self._steps.append(h)
            if s.input is not None:
                model.input_index(s.input)
                self._models.append(None)
            elif s.overrides is not None:
                ov = dict(base)
                for k, v in s.overrides(h).items():
                    ov[k] = ov.get(k, 1.0) * v
                self._models.append(compile_model(net, ov, backend))
            elif s.effect is not None:
                self._models.append(compile_model(_effect_at(net, s, h), base, backend))
            else:
                msg = f'source {s.name}: nothing to perturb (overrides, effect or input)'
                raise ConfigError(msg)
        self._step_array = np.array(self._steps)
        # the nonlinearity check's models at z = -+CHECK_SIGMAS sd (None: an input moves)
        self.check, self.defer_check = check, defer_check
        self._check_models: list[tuple[Model, Model] | None] = []
        for s in sources.sources if check else ():
            zs = (-CHECK_SIGMAS * s.sigma, CHECK_SIGMAS * s.sigma)
            if s.input is not None:
                self._check_models.append(None)
            elif s.overrides is not None:
                pair = []
                for z in zs:
                    ov = dict(base)
                    for k, v in s.overrides(z).items():
                        ov[k] = ov.get(k, 1.0) * v
                    pair.append(compile_model(net, ov, backend))
                self._check_models.append((pair[0], pair[1]))
            else:
                lo, hi = (compile_model(_effect_at(net, s, z), base, backend) for z in zs)
                self._check_models.append((lo, hi))
        self._departures: tuple[str, ...] = ()
        self._checked = True
        # a deferred check under way (its operating point until its first part starts it)
        self._pending: _Check | tuple[Equilibrium, Estimate, float | None] | None = None
        # the last refresh's forces and flags until its range is taken (_settle)
        self._box_due: tuple[Forces, tuple[int, ...]] | None = None
        self._sigma = np.array([s.sigma for s in sources.sources])
        # a refresh in one call into the compiled kernel (2D) where every source's model
        # has the nominal one's layout; else the numpy path (any backend)
        self._kernel = backend is Backend.COMPILED and model.dim == 2
        self._stats: list[FloatArray | None] = []
        if self._kernel:
            ints = kernel_layout(model, 0.0).ints
            for mz in self._models:
                lay = None if mz is None else kernel_layout(mz, 0.0)
                if lay is not None and not np.array_equal(lay.ints, ints):
                    self._kernel = False
                self._stats.append(None if lay is None else lay.stat)
        self._sens: Sensitivity | None = None
        self._std: Uncertainty | None = None
        self._last: Uncertainty | None = None  # the last result (returned again if equal)
        self._last_key: tuple[object, ...] = ()
        n = model.n_sites
        self._thr_delta: list[float] = [0.0] * n  # flag below: k sd + smoothing [m]
        self._thr_margin: list[float] = [0.0] * n  # flag below: k sd [N]
        self._kink: list[int] = [0] * n  # CURVE_KINK where a breakpoint widens a std
        self._p_sd: list[float] = [0.0] * n  # pressure std per site [Pa]
        self._p_cov: list[list[float]] = [[0.0] * n for _ in range(n)]  # [Pa^2]
        self._p_gap: list[list[float]] = [[0.0] * n for _ in range(n)]
        self._mu: list[float] = model.mu.tolist()
        # attachment nodes coloured so that no attachment has two of one colour
        self._pose_colours = _pose_colouring(model)
        self._node_colour = np.full(model.n_nodes, -1, dtype=np.int64)  # for the kernel
        for colour, (dofs, _, _) in enumerate(self._pose_colours):
            self._node_colour[dofs // model.dim] = colour
        # per axis, the coordinate of the site node each site-output row depends on
        u, kd = model.n_sites, model.dim - 1
        row_site = np.concatenate([np.tile(np.arange(u), 3), np.repeat(np.arange(u), kd)])
        self._row_dof = [model.site_node[row_site] * model.dim + c for c in range(model.dim)]
        finite = np.isfinite(model.mu)
        self._mu0 = np.where(finite, model.mu, 0.0)  # friction margin: 0 rows where no limit
        self._finite = finite.astype(float)
        self._tol = model.smoothing
        # the curves' breakpoints past the contact onset (padding columns dropped): the
        # normal curve on the compression, the odd tangential curve on |displacement|
        w = model.smoothing
        # per site the breakpoints past the contact onset and their slope steps (padding
        # dropped), for the breakpoint check
        self._kinks_n = [_kinks(xs, ks) for xs, ks in zip(model.nx, model.ndk, strict=True)]
        self._kinks_t = [_kinks(xs, ks) for xs, ks in zip(model.tx, model.tdk, strict=True)]
        self._nx = [_edges(row[1:], w) for row in model.nx]
        self._tx = [_edges(row[1:], w) for row in model.tx]
        self._state: list[int] = []  # contact states at the refresh
        self._lo: list[float] = []  # site coordinates' range that reuses it [m]
        self._hi: list[float] = []
        # the same for the compiled check (kernel.uncertainty_check): the states, the
        # range (lo, then hi), thresholds (delta, margin, mu, kink flag), pressure gaps
        self._state_arr = np.zeros(n, dtype=np.int64)
        self._box_arr = np.zeros(2 * n * model.dim)
        self._thr_arr = np.zeros(4 * n)
        self._gap_arr = np.zeros((n, n))
        self._flag_arr = np.zeros(n, dtype=np.int64)

    @property
    def sensitivity(self) -> Sensitivity | None:
        """The sensitivities in use (from the last refresh)."""
        return self._sens

    def update(self, eq: Equilibrium, est: Estimate, dt: float | None = None) -> Uncertainty:
        """The uncertainty of ``est``, the outputs of ``eq`` (a steady state; ``dt`` [s] the
        quasi-static step it was solved with, None: relaxed). Refreshes the sensitivities
        when the contact states, the curves' segments or the operating point changed.
        (On the compiled backend the check and the flags are one call into C,
        :meth:`_update_compiled`; this is their definition.)"""
        if self._kernel:
            return self._update_compiled(eq, est, dt)
        f = eq.forces
        delta = f.delta.tolist()
        state = est.state.tolist()
        stale = self._sens is None or state != self._state
        if not stale:
            for lo, v, hi in zip(self._lo, delta + f.ut.ravel().tolist(), self._hi, strict=True):
                if v < lo or v > hi:
                    stale = True
                    break
        if stale:
            self._refresh(self.sensitivities(eq, dt, tuple(state)))
            self._state = state
            self._start_check(eq, est, dt)
        sites, peak, peak_std = self._flags(f, delta, est)
        if stale:
            self._box(delta, f.ut.tolist(), f.fn.tolist(), sites)
        return self._result(sites, peak, peak_std)

    def _update_compiled(self, eq: Equilibrium, est: Estimate, dt: float | None) -> Uncertainty:
        """:meth:`update` with the staleness check and the per-site flags in C
        (``kernel.uncertainty_check``); the peak's std where another site may hold it
        stays in Python (:meth:`_flags`, rare)."""
        f = eq.forces
        flags = self._flag_arr
        stale, top, ties = 1, 0, 0
        if self._sens is not None:
            self._settle()
            stale, top, ties = self._check(f, est, True)
        if stale:
            state = est.state.tolist()
            self._refresh(self.sensitivities(eq, dt, tuple(state)))
            self._state = state
            self._state_arr = np.array(state, dtype=np.int64)
            self._start_check(eq, est, dt)
            _, top, ties = self._check(f, est, False)
            # the range that reuses these sensitivities is first read by the next input:
            # taken then, or before (the first part of a deferred check, after this
            # estimate is published)
            self._box_due = (f, tuple(flags.tolist()))
        if ties:
            return self._result(*self._flags(f, f.delta.tolist(), est))
        return self._result(tuple(flags.tolist()), False, self._p_sd[top] if self._p_sd else 0.0)

    def _settle(self) -> None:
        """Take the range of the last refresh (:meth:`_box`) if not yet taken."""
        due = self._box_due
        if due is not None:
            self._box_due = None
            f, sites = due
            self._box(f.delta.tolist(), f.ut.tolist(), f.fn.tolist(), sites)

    def _check(self, f: Forces, est: Estimate, check: bool) -> tuple[int, int, int]:
        """``kernel.uncertainty_check`` at this input against the last refresh."""
        reads = (f.delta, f.fn, f.f_trial, f.ut, est.pressure, est.state)
        refs = (self._state_arr, self._box_arr, self._thr_arr, self._gap_arr)
        try:
            return kernel_check(reads, refs, self._flag_arr, check)
        except ValueError:  # an array the kernel cannot read in place: copies it can
            copies = (*(np.ascontiguousarray(a, dtype=float) for a in reads[:5]),
                      np.ascontiguousarray(est.state, dtype=np.int64))  # fmt: skip
            return kernel_check(copies, refs, self._flag_arr, check)

    def _result(self, sites: tuple[int, ...], peak: bool, peak_std: float) -> Uncertainty:
        """The result for these flags, the same object as the last while nothing changed."""
        std = self._std
        assert std is not None
        key = (sites, peak, peak_std, self._departures, self._checked)
        last = self._last
        if (
            last is not None
            and last.translation_std is std.translation_std
            and key == self._last_key
        ):
            return last  # nothing changed since the last input: the same (frozen) result
        out = Uncertainty(
            std.translation_std,
            std.rotation_std,
            std.normal_force_std,
            std.pressure_std,
            peak_std,
            np.array(sites, dtype=np.int64),
            peak,
            std.sources,
            self._departures,
            self._checked,
            self.model.site_names,
        )
        self._last, self._last_key = out, key
        return out

    # -- the nonlinearity check

    def _start_check(self, eq: Equilibrium, est: Estimate, dt: float | None) -> None:
        """At a refresh: the nonlinearity check now, or (``defer_check``) in parts, one
        source at a time, then the verdict (:meth:`check_step`); until its last part the
        estimates are not trusted (``check_pending``). A refresh drops a check still
        under way: its sensitivities are no longer in use."""
        if not self.check:
            return
        if self.defer_check:  # the check itself is built by its first part
            self._pending, self._departures, self._checked = (eq, est, dt), (), False
        else:
            self._run_check(eq, est, dt)

    @property
    def check_pending(self) -> bool:
        """A deferred nonlinearity check has parts left to run (:meth:`check_step`)."""
        return self._pending is not None

    def check_step(self) -> bool:
        """Run the next part of a deferred nonlinearity check: one source's two solves per
        part, in source order, then a last part that gives the verdict (the live node: one
        part while no input waits); True when a part ran. The verdict is the one
        :meth:`departures` gives at the same operating point, and only the update after
        the last part reports it; a part that raises drops the check (the estimates stay
        ``check_pending`` until the next refresh)."""
        c = self._pending
        if c is None:
            return False
        self._pending = None
        self._settle()
        if isinstance(c, tuple):
            c = self._new_check(*c)
        if len(c.failed) < len(self.sources.sources):
            self._respond(c, len(c.failed))
            self._pending = c
            return True
        self._departures, self._checked = self._verdict(c.g, c.a, c.b, c.floor, c.failed), True
        self._last = None
        return True

    def finish_check(self) -> bool:
        """Run what is left of a deferred nonlinearity check (:meth:`check_step` until
        done); True when a part ran. The next :meth:`update` reports it."""
        ran = False
        while self.check_step():
            ran = True
        return ran

    def _run_check(self, eq: Equilibrium, est: Estimate, dt: float | None) -> None:
        self._departures, self._checked = self.departures(eq, est, dt), True

    def nonlinear_sources(
        self, eq: Equilibrium, est: Estimate, dt: float | None = None
    ) -> tuple[str, ...]:
        """The sources whose response out to ``+-CHECK_SIGMAS`` sd departs from first order
        on a published output (translation, rotation, normal force per site), in source
        order (:meth:`departures` says how each departs)."""
        return _departed(self.departures(eq, est, dt))

    def departures(
        self, eq: Equilibrium, est: Estimate, dt: float | None = None
    ) -> tuple[str, ...]:
        """How the sources' responses out to ``+-CHECK_SIGMAS`` sd depart from first order
        on a published output (translation, rotation, normal force per site): per source,
        in source order, ``skewed:<source>``, ``spread:<source>`` and/or
        ``solve_failed:<source>``.

        Per source two real solves (the model at ``z = -+CHECK_SIGMAS sigma``,
        warm-started at ``eq`` with its history) give ``y = y0 + a z + b z^2`` through
        three points (per sigma). Over independent sources that response has variance
        ``sum (a^2 + 2 b^2)`` and third central moment ``sum (6 a^2 b + 8 b^3)``. An output
        whose skewness exceeds ``SKEW_MAX`` (a one-sided response: a breakpoint or a
        contact change inside the band, or a heavy tail), or whose three-point std is
        beyond ``SPREAD_FACTOR`` of first order's, is beyond first order; the sources
        that make most of its departure are named, ``skewed`` or ``spread`` as that
        output departs. A perturbed solve that fails names its source ``solve_failed``."""
        return self._verdict(*self.responses(eq, est, dt))

    def _verdict(
        self, g: FloatArray, a: FloatArray, b: FloatArray, floor: FloatArray, failed: list[bool]
    ) -> tuple[str, ...]:
        """:meth:`departures` from the responses (:meth:`responses`)."""
        # y = y0 + sum_j (a_j z_j + b_j z_j^2), z_j ~ N(0, 1) independent: variance
        # sum (a^2 + 2 b^2), third central moment sum (6 a^2 b + 8 b^3)
        var = np.maximum((a**2 + 2.0 * b**2).sum(axis=1), floor**2)
        m3 = 6.0 * a**2 * b + 8.0 * b**3
        skew = m3.sum(axis=1) / var**1.5
        fo = np.maximum(np.sqrt((g**2).sum(axis=1)), floor)
        spread = np.sqrt(var) / fo
        skewed = np.abs(skew) > SKEW_MAX
        spreads = (spread > SPREAD_FACTOR) | (spread < 1.0 / SPREAD_FACTOR)
        # per flagged output, the sources that make its departure: those with at least
        # half the largest share of its third moment or of its extra variance
        share = np.abs(m3) + np.abs(a**2 + 2.0 * b**2 - g**2) * np.sqrt(var)[:, None]
        top = share >= 0.5 * share.max(axis=1, keepdims=True) if share.size else share > 0
        by_skew = (top & skewed[:, None]).any(axis=0).tolist()
        by_spread = (top & spreads[:, None]).any(axis=0).tolist()
        names = self.sources.names
        out: list[str] = []
        for j, name in enumerate(names):
            if by_skew[j]:
                out.append(f'skewed:{name}')
            if by_spread[j]:
                out.append(f'spread:{name}')
            if j < len(failed) and failed[j]:
                out.append(f'solve_failed:{name}')
        return tuple(out)

    def responses(
        self, eq: Equilibrium, est: Estimate, dt: float | None = None
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, list[bool]]:
        """Per published output (rows) and source (columns), per sigma: the first-order
        change ``g``, the half-difference ``a`` and the curvature ``b`` of the solves at
        ``-+CHECK_SIGMAS`` sd; per output the smallest std that matters (a fixed output,
        such as a lifted site's force, is compared with it), and per source whether a
        perturbed solve failed (:meth:`nonlinear_sources`)."""
        c = self._new_check(eq, est, dt)
        for j in range(len(self.sources.sources)):
            self._respond(c, j)
        return c.g, c.a, c.b, c.floor, c.failed

    def _new_check(self, eq: Equilibrium, est: Estimate, dt: float | None) -> _Check:
        """A check of the sensitivities in use at ``eq``, no source done yet."""
        sens = self._sens
        assert sens is not None
        n_pub = 2 * 3 * sens.n_att + sens.n_sites
        g = sens.G[:n_pub]
        # [m or rad], [N]
        floor = np.concatenate([np.full(6 * sens.n_att, 1e-7), np.full(sens.n_sites, 1e-4)])
        return _Check(eq, dt, _published(est), g, floor, np.zeros_like(g), np.zeros_like(g))

    def _respond(self, c: _Check, j: int) -> None:
        """Source ``j``'s two solves at ``-+CHECK_SIGMAS`` sd: its columns of ``c.a`` and
        ``c.b``, or that it failed (``c.failed`` grows by one)."""
        model, eq, src, h = self.model, c.eq, self.sources.sources[j], CHECK_SIGMAS
        pair = self._check_models[j]
        ys = []
        for k, sign in enumerate((-1.0, 1.0)):
            m, u = (model, eq.u.copy()) if pair is None else (pair[k], eq.u)
            if pair is None:
                assert src.input is not None
                u[model.input_index(src.input)] += sign * h * src.sigma
            try:
                e = solve_steady(m, u, guess=eq, history=eq.history, dt=c.dt, fallbacks=False)
            except (SolverError, InputError):
                break
            ys.append(_published(estimate(m, e)))
        c.failed.append(len(ys) < 2)
        if len(ys) == 2:
            c.a[:, j] = (ys[1] - ys[0]) / (2.0 * h)
            c.b[:, j] = (ys[1] + ys[0] - 2.0 * c.y0) / (2.0 * h * h)

    def _box(
        self, delta: list[float], ut: list[list[float]], fn: list[float], flags: tuple[int, ...]
    ) -> None:
        """The range of each site coordinate (compression, then tangential displacement)
        that reuses the sensitivities just computed: within ``refresh_m``, and inside the
        same zone of the site's piecewise-linear curve (a straight piece, or a breakpoint's
        smoothing band, where the slope moves continuously: there within
        ``BAND_FRACTION`` of its half-width). Not the zones of a site flagged near lift-off
        or slip (``flags``): its figures are already marked as beyond first order, and it
        is the one that moves most. A lifted site's tangential spring carries nothing: no
        limit (its return is a state change)."""
        lo, hi = [], []
        inf, r_far = math.inf, self.refresh_m
        for edges, d, flag in zip(self._nx, delta, flags, strict=True):
            moving = flag in (_CONTACT, _SLIP)
            a, b, r = (-inf, inf, r_far) if moving else self._zone(edges, d)
            lo.append(max(d - r, a))
            hi.append(min(d + r, b))
        for edges, row, fi, flag in zip(self._tx, ut, fn, flags, strict=True):
            for t in row:
                if fi <= 0.0:
                    lo.append(-inf)
                    hi.append(inf)
                    continue
                if flag in (_CONTACT, _SLIP):
                    lo.append(t - r_far)
                    hi.append(t + r_far)
                    continue
                # the odd curve's zones in |t|; the first straight piece spans zero
                a, b, r = self._zone(edges, abs(t))
                if a == -inf:
                    a = -b
                a, b = (a, b) if t >= 0.0 else (-b, -a)
                lo.append(max(t - r, a))
                hi.append(min(t + r, b))
        self._lo, self._hi = lo, hi
        self._box_arr = np.array(lo + hi)

    def _zone(self, edges: list[float], x: float) -> tuple[float, float, float]:
        """The zone of ``x`` among ``edges`` (breakpoints -+ the smoothing half-width):
        its ends and how far ``x`` may move in it [m]."""
        k = bisect_right(edges, x)
        a = edges[k - 1] if k else -math.inf
        b = edges[k] if k < len(edges) else math.inf
        return a, b, BAND_FRACTION * self._tol if k % 2 else self.refresh_m

    def _refresh(self, sens: Sensitivity) -> None:
        """Keep ``sens`` and what the per-input flags read from it (Python floats)."""
        model = self.model
        self._sens = sens
        sd = np.sqrt((sens.G**2).sum(axis=1))
        a3, u = 3 * sens.n_att, sens.n_sites
        fn_std = sd[2 * a3 : 2 * a3 + u]
        self._std = Uncertainty(
            sd[:a3].reshape(-1, 3),
            sd[a3 : 2 * a3].reshape(-1, 3),
            fn_std,
            fn_std / model.site_area,
            0.0,
            np.zeros(u, dtype=np.int64),
            False,
            self.sources.names,
        )
        k = self.flag_sigmas
        self._thr_delta = (k * sd[2 * a3 + u : 2 * a3 + 2 * u] + self._tol).tolist()
        self._thr_margin = (k * sd[2 * a3 + 2 * u : 2 * a3 + 3 * u]).tolist()
        ratio = sens.kink_ratio if sens.kink_ratio is not None else np.ones(u)
        self._kink = [_KINK if r > KINK_RATIO else 0 for r in ratio.tolist()]
        g = sens.G[2 * a3 : 2 * a3 + u] / model.site_area[:, None]
        cov = g @ g.T
        var = np.diag(cov)
        self._p_sd = np.sqrt(var).tolist()
        self._p_cov = cov.tolist()
        gap_var = np.maximum(var[:, None] + var[None, :] - 2.0 * cov, 0.0)
        gap = k * np.sqrt(gap_var)  # k sigma of p_i - p_j
        self._p_gap = gap.tolist()
        self._gap_arr = np.ascontiguousarray(gap)
        self._thr_arr = np.array(
            self._thr_delta + self._thr_margin + self._mu + [float(f) for f in self._kink]
        )

    # -- the refresh

    def sensitivities(
        self,
        eq: Equilibrium,
        dt: float | None = None,
        state: tuple[int, ...] | None = None,
        *,
        kernel: bool = True,
    ) -> Sensitivity:
        """Sensitivities at ``eq`` (the full first-order computation); ``state``: the
        contact states there if known (else computed); ``kernel`` False: the numpy
        reference path (:meth:`_evaluated`) even where the compiled kernel does it.

        ``dy/dz = dy/dz|q + dy/dq dq/dz``. One force evaluation of the nominal model at
        ``eq`` (its ``K`` builds the KKT matrix); per source one at ``(z = h, q)``: a
        column of ``dr/dz`` and of the site outputs' ``dy/dz|q``; one KKT solve for all
        columns. The site outputs (normal force, compression, friction margin, tangential
        displacement) depend on their own site node only, so their ``dy/dq`` comes from
        ``d`` more evaluations, each moving every site node along one axis at once; the
        attachment poses depend on ``q`` alone and are evaluated at ``q + h dq/dz``. So
        ``1 + n_src + d`` evaluations, no re-solve. Forward differences: every output is
        smooth over the steps away from the transitions that the flags mark.
        """
        model = self.model
        prep = eq.prep if eq.prep is not None else prepare(model, eq.u)
        factor = relax_factor(model, dt)
        if kernel and self._kernel:
            return self._compiled(eq, prep, factor, state)
        f0, A, y, jac, J_pose = self._evaluated(eq, prep, factor)
        sens = Sensitivity(
            y * self._sigma,
            eq.q.copy(),
            tuple(contact_states(model, f0).tolist()) if state is None else state,
            len(model.attachment_names),
            model.n_sites,
        )
        kink = self._kink_ratios(sens, prep, f0, A, jac, J_pose)
        return replace(sens, kink_ratio=kink)

    def _compiled(
        self, eq: Equilibrium, prep: Prepared, factor: FloatArray, state: tuple[int, ...] | None
    ) -> Sensitivity:
        """:meth:`sensitivities` (:meth:`_evaluated`, then :meth:`_kink_ratios`) in one
        call into the compiled kernel (2D), from each source's layout and input buffer."""
        model = self.model
        slip, relax = eq.history.slip, eq.history.relax
        stat, inp = kernel_layout(model, 0.0).stat, kernel_input(model, prep, slip, relax, factor)
        stats, inps = [], []
        for j, s in enumerate(self.sources.sources):
            mz, pz = self._perturbed(j, s, self._steps[j], eq.u)
            sj = self._stats[j]
            stats.append(stat if sj is None else sj)
            inps.append(kernel_input(mz, pz, slip, relax, factor))
        out = kernel_sensitivities(
            model, prep, eq.q, eq.lam, inp, stats, inps, self._step_array, self._sigma,
            self._node_colour, Q_STEP_M, KINK_SIGMAS,
        )  # fmt: skip
        if out is None:
            msg = 'uncertainty: singular KKT matrix at the operating point'
            raise InputError(msg)
        return Sensitivity(
            out.G,
            eq.q.copy(),
            tuple(contact_states(model, out.forces).tolist()) if state is None else state,
            len(model.attachment_names),
            model.n_sites,
            out.kink_ratio,
        )

    def _evaluated(
        self, eq: Equilibrium, prep: Prepared, factor: FloatArray
    ) -> tuple[Forces, FloatArray, FloatArray, list[FloatArray], FloatArray]:
        """The refresh's evaluations and solve (the readable definition; any backend):
        the nominal forces, the KKT matrix ``A``, ``dy/dz`` per unit z (rows as
        :class:`Sensitivity`), the site outputs' derivative along each axis of their site
        node, and the poses' Jacobian (6A, N)."""
        model = self.model
        slip, relax = eq.history.slip, eq.history.relax
        f0 = forces(model, prep, eq.q, None, slip, relax, factor, 'clip', True)
        assert f0.K is not None
        N, dim = model.n_dof, model.dim
        _, J = constraints(model, eq.q)
        A = kkt_matrix(model, f0.K, J, eq.lam)
        n_src = len(self.sources.sources)
        steps = self._step_array
        s0 = self._site_rows(f0)
        dr = np.zeros((N + len(eq.lam), n_src))
        ys = np.zeros((len(s0), n_src))  # site outputs' dy/dz at fixed q
        for j, s in enumerate(self.sources.sources):
            mz, pz = self._perturbed(j, s, self._steps[j], eq.u)
            fz = forces(mz, pz, eq.q, None, slip, relax, factor, 'clip', False)
            dr[:N, j] = fz.f - f0.f
            ys[:, j] = self._site_rows(fz) - s0
        dr /= steps
        ys /= steps
        try:
            dq = np.linalg.solve(A, -dr)[:N]
        except np.linalg.LinAlgError as err:
            msg = f'uncertainty: singular KKT matrix at the operating point ({err})'
            raise InputError(msg) from err
        # site outputs: each row's derivative along each axis of its site node
        dof = self._row_dof
        jac = []
        for c in range(dim):
            qc = eq.q.copy()
            qc[model.site_node * dim + c] += Q_STEP_M
            fc = forces(model, prep, qc, None, slip, relax, factor, 'clip', False)
            jac.append((self._site_rows(fc) - s0) / Q_STEP_M)
            ys += jac[c][:, None] * dq[dof[c]]
        # attachment poses: their Jacobian from one evaluation per node colour and axis
        # (no attachment has two nodes of one colour)
        a0 = _poses(model, eq.q, prep)
        J_pose = np.zeros((len(a0), N))
        for dofs, rows, owner in self._pose_colours:
            for c in range(dim):
                qc = eq.q.copy()
                qc[dofs + c] += Q_STEP_M
                dp = (_poses(model, qc, prep) - a0) / Q_STEP_M
                J_pose[rows, dofs[owner] + c] = dp[rows]
        return f0, A, np.vstack([J_pose @ dq, ys]), jac, J_pose

    def _kink_ratios(
        self,
        sens: Sensitivity,
        prep: Prepared,
        f0: Forces,
        A: FloatArray,
        jac: list[FloatArray],
        J_pose: FloatArray,
    ) -> FloatArray:
        """Per site: how far a breakpoint of its curves within ``KINK_SIGMAS`` sd of its
        compression or tangential displacement moves the published stds (translation,
        rotation, the other sites' normal forces), as the largest ratio of the std across
        it to the first-order std (1: no breakpoint near).

        Past a breakpoint the site's stiffness along its coordinate ``e`` (``-normal`` or a
        tangent) changes by the slope step ``dk``: ``A' = A - dk e e^T``, so
        ``dq/dz`` changes by ``v dk (e^T dq/dz) / (1 - dk e^T v)``, ``v = A^-1 e``
        (Sherman-Morrison): every output's sensitivity changes by ``w a^T`` with ``a``
        the coordinate's sensitivity. The output is then piecewise linear in the
        coordinate, ``y = g.z + w (a.z - d)_+``, and its std has a closed form
        (:func:`_kinked_std`). One solve for all breakpoints, no evaluation.
        """
        model = self.model
        n_u, dim, kd = model.n_sites, model.dim, model.dim - 1
        ratio = np.ones(n_u)
        a3 = 3 * sens.n_att
        G = sens.G
        comp = G[2 * a3 + n_u : 2 * a3 + 2 * n_u]
        tang = G[2 * a3 + 3 * n_u :]
        fn, delta, ut = f0.fn.tolist(), f0.delta.tolist(), f0.ut.tolist()
        sd_n = np.sqrt((comp**2).sum(axis=1)).tolist()
        sd_t = np.sqrt((tang**2).sum(axis=1)).tolist()
        # (site, the coordinate's sensitivity towards the breakpoint, its distance [m],
        # the slope step past it [N/m], the coordinate's direction in q (KKT-padded), sign)
        cands: list[tuple[int, FloatArray, float, float, FloatArray, float]] = []
        for i in range(n_u):
            if fn[i] <= 0.0:
                continue
            near = [
                (-prep.normal[i], comp[i], b - delta[i], dk)
                for b, dk in _near(self._kinks_n[i], delta[i], KINK_SIGMAS * sd_n[i], False)
            ]
            for k in range(kd):
                t, lim = ut[i][k], KINK_SIGMAS * sd_t[i * kd + k]
                near += [
                    (prep.tangent[i, k], tang[i * kd + k], b - t, dk)
                    for b, dk in _near(self._kinks_t[i], t, lim, True)
                ]
            node = int(model.site_node[i]) * dim
            for e_dir, a, d, dk in near:
                e = np.zeros(len(A))
                e[node : node + dim] = e_dir
                sgn = 1.0 if d > 0.0 else -1.0
                cands.append((i, sgn * a, abs(d), dk, e, sgn))
        if not cands:
            return ratio
        N = model.n_dof
        site = np.array([c[0] for c in cands])
        a_c = np.array([c[1] for c in cands])  # (C, n_src)
        d_c = np.array([c[2] for c in cands])
        step = np.array([c[3] for c in cands])
        E = np.array([c[4] for c in cands]).T  # (N + m, C)
        V = np.linalg.solve(A, E)[:N]
        fac = (
            np.array([c[5] for c in cands]) * step / (1.0 - step * np.einsum('nc,nc->c', E[:N], V))
        )
        # the published rows: attachment poses with a spread, then the normal forces (the
        # breakpoint's own site's force left out: the step acts on it directly)
        g_all = np.vstack([G[: 2 * a3], G[2 * a3 : 2 * a3 + n_u]])
        w_fn = jac[0][:n_u, None] * V[self._row_dof[0][:n_u]]
        for k in range(1, dim):
            w_fn = w_fn + jac[k][:n_u, None] * V[self._row_dof[k][:n_u]]
        W = np.vstack([J_pose @ V, w_fn]) * fac  # (R, C)
        W[2 * a3 + site, np.arange(len(cands))] = 0.0
        on = (g_all**2).sum(axis=1) > 0.0
        r = _kinked_std(g_all[on], a_c, W[on], d_c)
        np.maximum.at(ratio, site, r.max(axis=0))
        return ratio

    def _site_rows(self, f: Forces) -> FloatArray:
        """Normal force, compression, friction margin ``mu fn - |f_trial|`` (0 where a site
        has no friction limit) and tangential displacement per site (:class:`Sensitivity`)."""
        trial = (
            np.abs(f.f_trial[:, 0]) if f.f_trial.shape[1] == 1 else np.sqrt((f.f_trial**2).sum(1))
        )
        margin = (self._mu0 * f.fn - trial) * self._finite
        return np.concatenate([f.fn, f.delta, margin, f.ut.ravel()])

    def _perturbed(self, j: int, s: Source, z: float, u: FloatArray) -> tuple[Model, Prepared]:
        mz = self._models[j]
        if mz is None:
            assert s.input is not None
            uz = u.copy()
            uz[self.model.input_index(s.input)] += z
            return self.model, prepare(self.model, uz)
        # the perturbed model serves the refreshes alone: its static inputs are kept
        return mz, _static_inputs(mz, u)[0]

    def _flags(
        self, f: Forces, delta: list[float], est: Estimate
    ) -> tuple[tuple[int, ...], bool, float]:
        """Per-site first-order validity at the current estimate, whether the peak pressure
        may switch site, and the peak's std [Pa] (per input: Python floats, U is small)."""
        ft = f.f_trial
        trial = ft.ravel().tolist() if ft.shape[1] == 1 else np.sqrt((ft**2).sum(1)).tolist()
        # the compression within the onset's reach (its smoothing band, where the contact
        # law itself is curved, plus k sigma), or the tangential force within k sigma of
        # the friction bound (mu inf: no limit, never flagged)
        sites = tuple(
            _CONTACT if abs(d) < td else _SLIP if fi > 0.0 and abs(mu * fi - abs(tr)) < tm else kink
            for d, fi, tr, mu, td, tm, kink in zip(
                delta,
                f.fn.tolist(),
                trial,
                self._mu,
                self._thr_delta,
                self._thr_margin,
                self._kink,
                strict=True,
            )
        )
        if not sites:
            return sites, False, 0.0
        pressure = est.pressure.tolist()
        p_top = max(pressure)
        top = pressure.index(p_top)
        # sites that may hold the peak under the spread: the max switches between them
        ties = [
            i
            for i, (p, gap) in enumerate(zip(pressure, self._p_gap[top], strict=True))
            if p_top - p < gap and i != top
        ]
        if not ties:
            return sites, False, self._p_sd[top]
        return sites, True, max_std([top, *ties], pressure, self._p_cov)


def _pose_colouring(model: Model) -> list[tuple[IntArray, IntArray, IntArray]]:
    """Greedy colouring of the attachment nodes (nodes of one attachment conflict): per
    colour the first dofs of its nodes, the pose rows they move (rows flat as
    ``_poses``: the translations (A, 3), then the rotations (A, 3)) and, per row, which
    of those nodes moves it."""
    n_att = len(model.attachment_names)
    colour: dict[int, int] = {}
    for ids in model.attachment_nodes:
        used = {colour[int(n)] for n in ids if int(n) in colour}
        for n in ids:
            if int(n) not in colour:
                c = next(k for k in range(len(colour) + 1) if k not in used)
                colour[int(n)] = c
                used.add(c)
    out = []
    for c in sorted(set(colour.values())):
        nodes = [n for n, k in colour.items() if k == c]
        rows, owner = [], []
        for a, ids in enumerate(model.attachment_nodes):
            hit = [nodes.index(int(n)) for n in ids if int(n) in nodes]
            if hit:
                for r in (*range(3 * a, 3 * a + 3), *range(3 * (n_att + a), 3 * (n_att + a) + 3)):
                    rows.append(r)
                    owner.append(hit[0])
        out.append(
            (
                np.array(nodes, dtype=np.int64) * model.dim,
                np.array(rows, dtype=np.int64),
                np.array(owner, dtype=np.int64),
            )
        )
    return out


def _departed(departures: tuple[str, ...]) -> tuple[str, ...]:
    """The sources named in :meth:`Propagator.departures`, each once, in their order."""
    return tuple(dict.fromkeys(d.split(':', 1)[1] for d in departures))


def _kinks(xs: FloatArray, dks: FloatArray) -> tuple[list[float], list[float]]:
    keep = [(float(x), float(k)) for x, k in zip(xs[1:], dks[1:], strict=True) if x < 1e8 and k]
    return [x for x, _ in keep], [k for _, k in keep]


def _near(
    kinks: tuple[list[float], list[float]], x: float, lim: float, odd: bool
) -> list[tuple[float, float]]:
    """The breakpoints within ``lim`` of ``x`` [m] as ``(position, slope step met going
    there from x)``: ``kinks`` are a curve's sorted breakpoints and slope increments; an
    odd curve's are in ``|x|``, mirrored. The slope grows past a breakpoint moving away
    from zero and shrinks moving back."""
    xs, dks = kinks
    if lim <= 0.0:
        return []
    if not odd:
        lo, hi = bisect_left(xs, x - lim), bisect_right(xs, x + lim)
        return [(xs[k], dks[k] if xs[k] > x else -dks[k]) for k in range(lo, hi)]
    ax, sign = abs(x), 1.0 if x >= 0.0 else -1.0
    lo, hi = bisect_left(xs, ax - lim), bisect_right(xs, ax + lim)
    out = [(sign * xs[k], dks[k] if xs[k] > ax else -dks[k]) for k in range(lo, hi)]
    # across zero onto the other side's breakpoints (outward there)
    out += [(-sign * xs[k], dks[k]) for k in range(bisect_right(xs, lim - ax))]
    return out


def _kinked_std(g: FloatArray, a: FloatArray, w: FloatArray, d: FloatArray) -> FloatArray:
    """(R, C): the std of ``y_r = g_r.z + w_rc (a_c.z - d_c)_+`` over first order's
    ``|g_r|``, ``z ~ N(0, I)`` (per sigma), ``d >= 0``; rows ``g`` (R, n) with ``|g_r| > 0``,
    breakpoints ``a`` (C, n), ``d`` (C,). ``g.z = beta u + eps`` with ``u = a.z ~ N(0,
    s^2)`` and ``eps`` independent of it; the moments of ``(u - d)_+`` are those of a
    truncated normal."""
    s2 = (a**2).sum(axis=1)
    s = np.sqrt(s2)
    beta = (g @ a.T) / s2
    t = d / s
    pdf = np.exp(-0.5 * t * t) / math.sqrt(2.0 * math.pi)
    sf = 0.5 * erfc(t / math.sqrt(2.0))
    e1 = s * pdf - d * sf  # E[(u - d)_+]
    e2 = (s2 + d * d) * sf - d * s * pdf  # E[(u - d)_+^2]
    eu = s2 * sf  # E[u (u - d)_+]
    g2 = (g**2).sum(axis=1)[:, None]
    var = g2 + 2.0 * eu * beta * w + (e2 - e1 * e1) * w * w
    return np.asarray(np.sqrt(np.maximum(var, 0.0) / g2))


def _edges(breakpoints: FloatArray, w: float) -> list[float]:
    """Each breakpoint's smoothing band ``[x - w, x + w]`` as sorted edges [m] (padding
    columns dropped); odd zones between them are inside a band."""
    return [float(x + s) for x in breakpoints if x < 1e8 for s in (-w, w)]


def _published(e: Estimate) -> FloatArray:
    """The outputs the node publishes a std for, in :class:`Sensitivity` row order:
    translation (A*3) [m], rotation (A*3) [rad], normal force (U) [N]."""
    return np.concatenate([e.translation.ravel(), e.rotation.ravel(), e.normal_force])


def _effect_at(net: Network, s: Source, z: float) -> Network:
    assert s.effect is not None
    name, p = s.effect
    eff = net.effects[name]
    v = eff.params[p]
    params = {**eff.params, p: v * math.exp(z) if s.log else v + z}
    return net.with_effect(name, enabled=True, **params)


def _poses(model: Model, q: FloatArray, prep: Prepared) -> FloatArray:
    """The attachments' translation (A, 3) [m] and rotation (A, 3) [rad], flat, as
    ``outputs.estimate`` computes them."""
    if model.dim == 2:
        trans, rot = _attachments_2d(model, q, prep)
    else:
        trans, rot = _attachments(model, q.reshape(-1, model.dim), prep)
    return np.concatenate([trans.ravel(), rot.ravel()])


def max_std(ids: list[int], mean: list[float], cov: list[list[float]]) -> float:
    """Std of ``max_i x_i`` over ``ids`` for jointly normal ``x`` (``mean``, ``cov``; any
    unit), by Clark's approximation (Clark 1961, Operations Research 9(2): the max of two
    correlated normals has exact first two moments; the max of more is taken pairwise,
    each intermediate max treated as normal). Where one ``x_i`` clearly exceeds the
    others this is its own std; for tied values it is narrower than either."""
    i0 = ids[0]
    m, v = mean[i0], cov[i0][i0]
    c = [cov[i0][j] for j in ids]  # cov(max so far, x_j)
    for k in range(1, len(ids)):
        j = ids[k]
        mj, vj, cj = mean[j], cov[j][j], c[k]
        a2 = v + vj - 2.0 * cj
        if a2 <= 1e-300:  # identical variables: the max is either
            continue
        a = math.sqrt(a2)
        al = (m - mj) / a
        phi = math.exp(-0.5 * al * al) / math.sqrt(2.0 * math.pi)
        big = 0.5 * math.erfc(-al / math.sqrt(2.0))  # Phi(al)
        small = 1.0 - big
        m1 = m * big + mj * small + a * phi
        m2 = (m * m + v) * big + (mj * mj + vj) * small + (m + mj) * a * phi
        c = [cl * big + cov[j][ids[n]] * small for n, cl in enumerate(c)]
        m, v = m1, max(m2 - m1 * m1, 0.0)
    return math.sqrt(v)
