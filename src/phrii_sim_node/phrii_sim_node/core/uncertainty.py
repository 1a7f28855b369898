"""Uncertainty of an estimate, propagated to first order through the equilibrium.

Each uncertain quantity is a :class:`Source`: one coordinate ``z ~ N(0, sigma^2)``, either
the log of a multiplier (a modulus or stiffness scale, an effect parameter with a
log-symmetric interval) or an additive offset (an input, in its unit). Sources are
independent. At an equilibrium ``x = (q, lambda)`` of the KKT system ``r(x; z) = 0``
(``solvers._newton``), with the contacts' active set as solved,

    dx/dz = -A^-1 dr/dz,   A = [[K + sum lambda d2phi, J^T], [J, 0]]

and each output ``y`` (attachment pose, per-site normal force and pressure) moves by
``dy/dz = dy/dq dq/dz + dy/dz|q``. Both ``dr/dz`` and the total ``dy/dz`` are central
differences in ``z`` (step ``1e-3 sigma``) of the model's own force evaluation, so every
law is differentiated as written once (one engine). With ``G = dy/dz diag(sigma)`` the
output covariance is ``G G^T`` and the standard deviations its row norms.

First order fails where the active set can change under the spread: a site whose
compression is within a few sigma of the contact onset (it may lift off or come back),
a site whose tangential force is within a few sigma of its friction bound (it may start
or stop slipping), and the peak pressure where two sites' pressures are within a few
sigma of each other (the max switches site). :class:`Propagator` flags those.

The live node builds one :class:`Propagator` per model and calls :meth:`Propagator.update`
per input; sensitivities are refreshed only when the operating point moves by more than
``refresh_m`` or the contact states change, and reused in between.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum, IntEnum

import numpy as np
from numpy.typing import NDArray

from .calibration import dorsal_tissue_modulus, overrides_from_map
from .errors import ConfigError, InputError
from .model import Forces, Model, Prepared, compile_model, contact_states
from .network import Network
from .outputs import Estimate, _attachments, _attachments_2d
from .solvers import Equilibrium, constraints, forces, kkt_matrix, prepare, relax_factor

FloatArray = NDArray[np.float64]
Overrides = Callable[[float], dict[str, float]]

#: z = ln(multiplier) of a range [lower, upper] read as nominal * exp(+-2 sigma)
RANGE_SIGMAS = 2.0
#: half-width of a 95% interval in sigma (normal)
CI95_SIGMAS = 1.959963984540054
#: finite-difference step in z, as a fraction of the source's sigma
FD_FRACTION = 1e-3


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
    ``+-2 sigma`` in log (sigma = ln(upper / lower) / 4); priors on ``skip`` paths left out."""
    out = []
    for pr in net.priors:
        if skip and pr.path in skip:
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


def build_sources(model: Model, settings: Settings) -> Sources:
    """The sources ``settings`` turns on for ``model`` (whose network is read). A map
    source replaces priors on the same paths (the map measures what they guess)."""
    net = model.network
    out: list[Source] = []
    base: dict[str, float] = {}
    skip: set[str] = set()
    if settings.map is not None:
        src, base = map_source(net, settings.map)
        out.append(src)
        skip = set(base)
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

    @property
    def trusted(self) -> bool:
        """First order holds for this estimate (no site near a transition, a clear peak)."""
        return not self.peak_ambiguous and not bool(self.site_first_order.any())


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
        self._sens: Sensitivity | None = None
        self._std: Uncertainty | None = None
        self._last: Uncertainty | None = None  # the last result (returned again if equal)
        self._last_key: tuple[object, ...] = ()
        n = model.n_sites
        self._sd_delta: list[float] = [0.0] * n
        self._sd_margin: list[float] = [0.0] * n
        self._p_sd: list[float] = [0.0] * n  # pressure std per site [Pa]
        self._p_cov: list[list[float]] = [[0.0] * n for _ in range(n)]  # [Pa^2]
        self._p_gap_sd: list[list[float]] = [[0.0] * n for _ in range(n)]  # std of p_i - p_j
        self._mu: list[float] = model.mu.tolist()
        finite = np.isfinite(model.mu)
        self._mu0 = np.where(finite, model.mu, 0.0)  # friction margin: 0 rows where no limit
        self._finite = finite.astype(float)
        self._tol = model.smoothing
        # the curves' breakpoints past the contact onset (padding columns dropped): the
        # normal curve on the compression, the odd tangential curve on |displacement|
        self._nx = [[float(x) for x in row[1:] if x < 1e8] for row in model.nx]
        self._tx = [[float(x) for x in row[1:] if x < 1e8] for row in model.tx]
        self._at: tuple[float, ...] = ()  # site coordinates at the refresh [m]
        self._segments: tuple[int, ...] = ()

    @property
    def sensitivity(self) -> Sensitivity | None:
        """The sensitivities in use (from the last refresh)."""
        return self._sens

    def update(self, eq: Equilibrium, est: Estimate, dt: float | None = None) -> Uncertainty:
        """The uncertainty of ``est``, the outputs of ``eq`` (a steady state; ``dt`` [s] the
        quasi-static step it was solved with, None: relaxed). Refreshes the sensitivities
        when the contact states, the curves' segments or the operating point changed."""
        f = eq.forces
        delta, fn = f.delta.tolist(), f.fn.tolist()
        kd = self.model.dim - 1
        # a lifted site's tangential spring carries nothing (and its slip is reset)
        tang = [t if fn[i // kd] > 0.0 else 0.0 for i, t in enumerate(f.ut.ravel().tolist())]
        at = (*delta, *tang)
        state = tuple(est.state.tolist())
        segments = (
            *(bisect_right(xs, d) for xs, d in zip(self._nx, delta, strict=True)),
            *(bisect_right(self._tx[i // kd], abs(t)) for i, t in enumerate(tang)),
        )
        sens = self._sens
        lim = self.refresh_m
        if (
            sens is None
            or sens.state != state
            or segments != self._segments
            or any(abs(a - b) > lim for a, b in zip(at, self._at, strict=True))
        ):
            self._refresh(self.sensitivities(eq, dt, state))
            self._at, self._segments = at, segments
        std = self._std
        assert std is not None
        sites, peak, peak_std = self._flags(f, delta, fn, est)
        key = (sites, peak, peak_std)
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
        )
        self._last, self._last_key = out, key
        return out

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
        self._sd_delta = sd[2 * a3 + u : 2 * a3 + 2 * u].tolist()
        self._sd_margin = sd[2 * a3 + 2 * u : 2 * a3 + 3 * u].tolist()
        g = sens.G[2 * a3 : 2 * a3 + u] / model.site_area[:, None]
        cov = g @ g.T
        var = np.diag(cov)
        self._p_sd = np.sqrt(var).tolist()
        self._p_cov = cov.tolist()
        self._p_gap_sd = np.sqrt(np.maximum(var[:, None] + var[None, :] - 2.0 * cov, 0.0)).tolist()

    # -- the refresh

    def sensitivities(
        self, eq: Equilibrium, dt: float | None = None, state: tuple[int, ...] | None = None
    ) -> Sensitivity:
        """Sensitivities at ``eq`` (the full first-order computation); ``state``: the
        contact states there if known (else computed).

        One force evaluation of the nominal model at ``eq`` (its ``K`` builds the KKT
        matrix), then per source one at ``(z = h, q)`` (a column of ``dr/dz``) and, after
        one KKT solve for all columns, one at ``(z = h, q + h dq/dz)`` (the column of the
        total ``dy/dz``): ``1 + 2 n_src`` evaluations, no re-solve. Forward differences:
        every output is smooth in ``z`` over ``h = 1e-3 sigma`` away from the transitions
        that the flags mark, and a forward step costs half a central one.
        """
        model = self.model
        prep = eq.prep if eq.prep is not None else prepare(model, eq.u)
        hist, factor = eq.history, relax_factor(model, dt)
        slip, relax = hist.slip, hist.relax
        f0 = forces(model, prep, eq.q, None, slip, relax, factor, 'clip', True)
        assert f0.K is not None
        N = model.n_dof
        _, J = constraints(model, eq.q)
        A = kkt_matrix(model, f0.K, J, eq.lam)
        n_src = len(self.sources.sources)
        dr = np.zeros((N + len(eq.lam), n_src))
        preps: list[tuple[Model, Prepared]] = []
        for j, s in enumerate(self.sources.sources):
            mz, pz = self._perturbed(j, s, self._steps[j], eq.u)
            fz = forces(mz, pz, eq.q, None, slip, relax, factor, 'clip', False)
            dr[:N, j] = (fz.f - f0.f) / self._steps[j]
            preps.append((mz, pz))
        try:
            dx = np.linalg.solve(A, -dr)
        except np.linalg.LinAlgError as err:
            msg = f'uncertainty: singular KKT matrix at the operating point ({err})'
            raise InputError(msg) from err
        y0 = _outputs(model, prep, eq.q, f0, self._mu0, self._finite)
        G = np.zeros((len(y0), n_src))
        for j, (mz, pz) in enumerate(preps):
            h = self._steps[j]
            qz = eq.q + h * dx[:N, j]
            fz = forces(mz, pz, qz, None, slip, relax, factor, 'clip', False)
            G[:, j] = (_outputs(mz, pz, qz, fz, self._mu0, self._finite) - y0) * (
                self.sources.sources[j].sigma / h
            )
        return Sensitivity(
            G,
            eq.q.copy(),
            tuple(contact_states(model, f0).tolist()) if state is None else state,
            len(model.attachment_names),
            model.n_sites,
        )

    def _perturbed(self, j: int, s: Source, z: float, u: FloatArray) -> tuple[Model, Prepared]:
        mz = self._models[j]
        if mz is None:
            assert s.input is not None
            uz = u.copy()
            uz[self.model.input_index(s.input)] += z
            return self.model, prepare(self.model, uz)
        return mz, prepare(mz, u)

    def _flags(
        self, f: Forces, delta: list[float], fn: list[float], est: Estimate
    ) -> tuple[tuple[int, ...], bool, float]:
        """Per-site first-order validity at the current estimate, whether the peak pressure
        may switch site, and the peak's std [Pa] (per input: Python floats, U is small)."""
        k = self.flag_sigmas
        n = self.model.n_sites
        sites = [0] * n
        trial = (
            np.abs(f.f_trial[:, 0]) if f.f_trial.shape[1] == 1 else np.sqrt((f.f_trial**2).sum(1))
        )
        rows = zip(
            delta,
            fn,
            trial.tolist(),
            self._mu,
            self._sd_delta,
            self._sd_margin,
            strict=True,
        )
        for i, (d, fi, tr, mu, sd_d, sd_m) in enumerate(rows):
            # within the smoothing band of the onset the contact law itself is curved
            if abs(d) < k * sd_d + self._tol:
                sites[i] = int(FirstOrder.CONTACT_TRANSITION)
            elif fi > 0.0 and math.isfinite(mu) and abs(mu * fi - tr) < k * sd_m:
                sites[i] = int(FirstOrder.SLIP_TRANSITION)
        if n == 0:
            return tuple(sites), False, 0.0
        pressure = est.pressure.tolist()
        top = max(range(n), key=pressure.__getitem__)
        p_top, gap_sd = pressure[top], self._p_gap_sd[top]
        # sites that may hold the peak under the spread: the max switches between them
        ties = [i for i in range(n) if i != top and p_top - pressure[i] < k * gap_sd[i]]
        if not ties:
            return tuple(sites), False, self._p_sd[top]
        return tuple(sites), True, max_std([top, *ties], pressure, self._p_cov)


def _effect_at(net: Network, s: Source, z: float) -> Network:
    assert s.effect is not None
    name, p = s.effect
    eff = net.effects[name]
    v = eff.params[p]
    params = {**eff.params, p: v * math.exp(z) if s.log else v + z}
    return net.with_effect(name, enabled=True, **params)


def _outputs(
    model: Model, prep: Prepared, q: FloatArray, f: Forces, mu0: FloatArray, finite: FloatArray
) -> FloatArray:
    """The rows of :class:`Sensitivity` at ``q`` with forces ``f`` (the attachment poses as
    ``outputs.estimate`` computes them)."""
    if model.dim == 2:
        trans, rot = _attachments_2d(model, q, prep)
    else:
        trans, rot = _attachments(model, q.reshape(-1, model.dim), prep)
    trial = np.abs(f.f_trial[:, 0]) if f.f_trial.shape[1] == 1 else np.sqrt((f.f_trial**2).sum(1))
    # mu fn - |f_trial| [N] (0 rows where a site has no friction limit)
    margin = (mu0 * f.fn - trial) * finite
    return np.concatenate([trans.ravel(), rot.ravel(), f.fn, f.delta, margin, f.ut.ravel()])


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
