"""A truth whose contact physics is not the core's (SYNTHETIC DATA): each dorsal plate is
a rigid body on a many-spring unilateral (Winkler) foundation, each palmar strap unit a
pad on its own foundation, and each strap a belt with one tension over both of its
segments. Written with numpy and scipy only (no core element code), with its own
equilibrium solve (``scipy.optimize.root``), so the analysis model never made the data.

What differs from the core's lumped network, on purpose:

- the foundation is continuous along the plate (``N_SPRINGS`` springs) with an
  exponential (Fung-type) stress-compression law per unit area, not two sites with
  piecewise-linear layered moduli;
- a strap is a belt through a loop at its strap unit (equal tension in both segments)
  whose webbing stiffens with elongation, and a slack belt carries nothing;
- the linkage bushing stiffens with its deflection.

Geometry, layer thicknesses, initial moduli, pretension and moment follow the network
document (positions in the bone frame, +moment = extension on the phalanx plate), so the
sign conventions are the project's. Each catalogue effect has its own implementation
here (see :class:`WinklerTruth`). Units SI throughout.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import root

from ...core.errors import SolverError

FloatArray = NDArray[np.float64]

N_SPRINGS = 24  # springs per dorsal plate
BETA = 6.0  # exponential stiffening of the foundation law (tangent x e^(BETA strain))
SHEAR_RATIO = 0.4  # tangential areal stiffness / normal areal stiffness
BLEND_M = 2.0e-5  # smoothing of contact onset [m]
BLEND_N = 0.02  # smoothing of belt slack [N]
WEB_STIFFEN_M = 0.005  # webbing stiffness doubles at this elongation [m]
BUSHING_STIFFEN_M = 0.003  # bushing stiffness doubles at this deflection [m]
MAX_STRAIN = 0.9
#: areal stiffness of the foundation / the layers' 1D series stiffness (a thin bonded
#: layer under a 10 mm wide plate bulges sideways; an engineering choice, not a reading)
FOUNDATION = 0.7


def _softplus(x: FloatArray, w: float) -> FloatArray:
    return np.asarray(w * np.logaddexp(0.0, x / w))


def _law(strain: FloatArray, k0h: float) -> FloatArray:
    """Stress [Pa] at compressive strain: exponential, continued linearly beyond
    MAX_STRAIN (the solver may pass there on its way)."""
    e = np.minimum(strain, MAX_STRAIN)
    sig = k0h / BETA * np.expm1(BETA * e)
    return np.asarray(sig + k0h * math.exp(BETA * MAX_STRAIN) * (strain - e))


@dataclass
class Region:
    """A contact region: springs at ``r`` (k, 2) relative to its body's reference point,
    area ``area`` (k,) [m^2] each, stack thickness ``h`` [m], initial areal stiffness
    ``k0`` [Pa/m], outward normal ``normal`` (2,), whether the palm thickens under it."""

    body: int  # 0, 1: plates A and B (3 dof); 2, 3: strap units (2 dof)
    r: FloatArray
    area: FloatArray
    h: float
    k0: float
    normal: FloatArray
    thickens: bool


class WinklerTruth:
    """The truth model of one subject (network document ``doc``) with ``effects`` (catalogue
    names and parameters) and the analysis model's prior multipliers ``priors`` applied to
    the corresponding quantities.

    Effects, in this model's own terms: stiffening adds ``(ratio - 1)`` times the initial
    slope beyond the onset strain; co-contraction pushes the palm out by ``gain |moment|``
    under the thickening pads; series compliance puts a spring of that stiffness between
    each region's foundation and its bone; slip caps each spring's tangential force at
    ``mu`` times its normal force (anchors return-mapped after each step); relaxation adds
    a Maxwell branch per spring (backward Euler); strap elasticity sets the webbing
    stiffness."""

    def __init__(
        self,
        doc: Mapping[str, Any],
        effects: Mapping[str, Mapping[str, float]],
        priors: Mapping[str, float],
    ) -> None:
        self.effects = {k: dict(v) for k, v in effects.items()}
        nodes = {k: np.array(v['position_m'], dtype=float) for k, v in doc['nodes'].items()}
        mats = doc['materials']
        att = doc['attachments']
        scale = {m: 1.0 for m in mats}
        strap_scale = 1.0
        site_nodes = {s['node'] for s in doc['sites'].values()}
        for path, v in priors.items():
            parts = path.split('.')
            if parts[0] == 'materials':
                scale[parts[1]] *= float(v)
            elif parts[0] == 'straps':
                strap_scale *= float(v)
            elif parts[0] == 'attachments' and parts[-1] == 'shift_m':
                # a plate's placement: its pads move along the bone (x), its joint stays
                for n in att[parts[1]]['nodes']:
                    if n in site_nodes:
                        nodes[n][0] += float(v)
        self.plate_nodes = [
            list(att['metacarpal_plate']['nodes']),
            list(att['phalanx_plate']['nodes']),
        ]
        self.ref = [np.mean([nodes[n] for n in ns], axis=0) for ns in self.plate_nodes]
        self.units = ['n3', 'n4']
        self.unit_ref = [nodes[n] for n in self.units]
        self.regions: list[Region] = []
        by_plate: dict[int, list[dict[str, Any]]] = {0: [], 1: []}
        for site in doc['sites'].values():
            for b, ns in enumerate(self.plate_nodes):
                if site['node'] in ns:
                    by_plate[b].append(site)
            if site['node'] in self.units:
                b = 2 + self.units.index(site['node'])
                h, k0 = self._stack(site, mats, scale)
                self.regions.append(
                    Region(
                        b,
                        np.zeros((1, 2)),
                        np.array([float(site['contact_length_m']) * float(site['width_m'])]),
                        h,
                        k0,
                        np.array(site['normal'], dtype=float),
                        bool(site.get('thickens', False)),
                    )
                )
        for b, sites in by_plate.items():
            xs = [float(nodes[s['node']][0]) for s in sites]
            half = [0.5 * float(s['contact_length_m']) for s in sites]
            lo = min(x - h for x, h in zip(xs, half, strict=True))
            hi = max(x + h for x, h in zip(xs, half, strict=True))
            y = float(np.mean([nodes[s['node']][1] for s in sites]))
            hs, ks = zip(*(self._stack(s, mats, scale) for s in sites), strict=True)
            edges = np.linspace(lo, hi, N_SPRINGS + 1)
            xc = 0.5 * (edges[1:] + edges[:-1])
            width = float(sites[0]['width_m'])
            r = np.stack([xc, np.full(N_SPRINGS, y)], axis=1) - self.ref[b][None, :]
            self.regions.append(
                Region(
                    b,
                    r,
                    np.full(N_SPRINGS, (hi - lo) / N_SPRINGS * width),
                    float(np.mean(hs)),
                    float(np.mean(ks)),
                    np.array(sites[0]['normal'], dtype=float),
                    False,
                )
            )
        self.regions.sort(key=lambda g: g.body)
        # belts: (plate, the plate's two node offsets, strap unit, natural stiffness)
        self.belts = []
        for st in doc['straps'].values():
            segs = st['segments']
            unit = self.units.index(segs[0][1])
            plate = next(b for b, ns in enumerate(self.plate_nodes) if segs[0][0] in ns)
            offs = np.array([nodes[s[0]] - self.ref[plate] for s in segs])
            k = float(st['stiffness_n_per_m']) * strap_scale
            if 'strap_elasticity' in self.effects:
                k = float(self.effects['strap_elasticity']['stiffness_n_per_m'])
            # each segment a separate strap of k in the network: a belt of two in series
            self.belts.append((plate, offs, unit, 0.5 * k))
        bu = next(iter(doc['bushings'].values()))
        self.bush = [
            next(b for b, ns in enumerate(self.plate_nodes) if n in ns) for n in bu['nodes']
        ]
        self.bush_off = [
            nodes[n] - self.ref[b] for n, b in zip(bu['nodes'], self.bush, strict=True)
        ]
        self.kb = float(bu['stiffness_n_per_m'])
        self.n_series = len(self.regions) if 'series_compliance' in self.effects else 0
        self.slip = [np.zeros(len(g.area)) for g in self.regions]
        self.relax = [np.zeros(len(g.area)) for g in self.regions]
        self.x = np.zeros(10 + self.n_series)
        self._fastened: dict[float, list[float]] = {}
        self._last_torque = 0.0
        self._constant = False  # belts as constant forces (the fastening equilibrium)

    @staticmethod
    def _stack(
        site: Mapping[str, Any], mats: Mapping[str, Any], scale: Mapping[str, float]
    ) -> tuple[float, float]:
        """Stack thickness [m] and initial areal stiffness [Pa/m] (layers in series)."""
        h = 0.0
        c = 0.0
        for layer in site['normal_layers']:
            t = float(layer['thickness_m'])
            e0 = float(mats[layer['material']]['modulus_pa'][0]) * scale[layer['material']]
            h += t
            c += t / e0
        return h, FOUNDATION / c

    # ------------------------------------------------------------------ kinematics

    def _pose(self, x: FloatArray, body: int) -> tuple[FloatArray, float]:
        if body < 2:
            return x[3 * body : 3 * body + 2], float(x[3 * body + 2])
        j = 6 + 2 * (body - 2)
        return x[j : j + 2], 0.0

    @staticmethod
    def _rot(th: float, r: FloatArray) -> FloatArray:
        c, s = math.cos(th), math.sin(th)
        return np.stack([c * r[:, 0] - s * r[:, 1], s * r[:, 0] + c * r[:, 1]], axis=1)

    # ------------------------------------------------------------------ forces

    def _region_forces(
        self, g_i: int, x: FloatArray, torque: float, dt: float | None
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Spring forces on the body (k, 2), their points relative to the body's current
        reference point (k, 2), normal forces (k,) and tangential trials (k,)."""
        g = self.regions[g_i]
        d, th = self._pose(x, g.body)
        rr = self._rot(th, g.r)
        u = d[None, :] + rr - g.r  # displacement of each spring's top [m]
        n = g.normal
        t_dir = np.array([-n[1], n[0]])
        comp = -(u @ n)
        if g.thickens and 'co_contraction_thickening' in self.effects:
            comp = comp + self.effects['co_contraction_thickening']['gain_m_per_nm'] * abs(torque)
        if self.n_series:
            comp = comp - x[10 + g_i]
        cp = _softplus(comp, BLEND_M)
        strain = cp / g.h
        sig = _law(strain, g.k0 * g.h)
        if 'tissue_strain_stiffening' in self.effects:
            p = self.effects['tissue_strain_stiffening']
            onset, ratio = float(p['onset_strain']), float(p['ratio'])
            sig = sig + (ratio - 1.0) * g.k0 * g.h * _softplus(strain - onset, 0.005)
        fn = g.area * sig
        if 'viscoelastic_relaxation' in self.effects and dt is not None:
            p = self.effects['viscoelastic_relaxation']
            a = dt / float(p['tau_s'])
            km = float(p['stiffness_ratio']) * g.k0 * g.area
            fn = _softplus(fn + km * (cp - self.relax[g_i]) / (1.0 + a), 1e-3)
        kt = SHEAR_RATIO * g.k0 * g.area
        trial = -kt * ((u @ t_dir) - self.slip[g_i])
        ft = trial
        if 'interface_slip' in self.effects:
            cap = float(self.effects['interface_slip']['mu']) * fn + 1e-9
            ft = trial / (1.0 + (trial / cap) ** 20) ** 0.05
        f = fn[:, None] * n[None, :] + ft[:, None] * t_dir[None, :]
        return f, rr, fn, trial

    def residual(
        self, x: FloatArray, torque: float, pretension: float, dt: float | None
    ) -> FloatArray:
        """Force and moment balance (N, N m scaled by 1/0.02 m) of every body, and the
        series springs' balance when series compliance is on."""
        res = np.zeros_like(x)

        def add(body: int, f: FloatArray, arm: FloatArray) -> None:
            if body < 2:
                res[3 * body : 3 * body + 2] += f.sum(axis=0)
                res[3 * body + 2] += float(np.sum(arm[:, 0] * f[:, 1] - arm[:, 1] * f[:, 0])) / 0.02
            else:
                j = 6 + 2 * (body - 2)
                res[j : j + 2] += f.sum(axis=0)

        for g_i, g in enumerate(self.regions):
            f, rr, fn, _ = self._region_forces(g_i, x, torque, dt)
            add(g.body, f, rr)
            if self.n_series:
                ks = float(self.effects['series_compliance']['stiffness_n_per_m'])
                res[10 + g_i] = (ks * x[10 + g_i] - float(fn.sum())) / 10.0
        for b_i, (plate, offs, unit, k) in enumerate(self.belts):
            d, th = self._pose(x, plate)
            pts = self.ref[plate] + d + self._rot(th, offs)
            pu = self.unit_ref[unit] + x[6 + 2 * unit : 8 + 2 * unit]
            vec = pu[None, :] - pts
            lens = np.linalg.norm(vec, axis=1)
            if self._constant:
                tension = pretension
            else:
                e = float(lens.sum()) - self._fastened[pretension][b_i]
                t_raw = pretension + k * e * (1.0 + abs(e) / WEB_STIFFEN_M)
                tension = float(_softplus(np.array([t_raw]), BLEND_N)[0])
            f = tension * vec / lens[:, None]
            add(plate, f, pts - self.ref[plate] - d)
            add(2 + unit, -f, np.zeros_like(f))
        (a, b), (oa, ob) = self.bush, self.bush_off
        da, tha = self._pose(x, a)
        db, thb = self._pose(x, b)
        ra = self._rot(tha, oa[None, :])
        rb = self._rot(thb, ob[None, :])
        sep = (self.ref[a] + da + ra) - (self.ref[b] + db + rb)
        fb = -self.kb * sep * (1.0 + float(np.sum(sep**2)) / BUSHING_STIFFEN_M**2)
        add(a, fb, ra)
        add(b, -fb, rb)
        # the actuator: +moment on the phalanx plate, the reaction on the metacarpal plate
        res[5] += torque / 0.02
        res[2] -= torque / 0.02
        return res

    def _belt_lengths(self, x: FloatArray) -> list[float]:
        out = []
        for plate, offs, unit, _ in self.belts:
            d, th = self._pose(x, plate)
            pts = self.ref[plate] + d + self._rot(th, offs)
            pu = self.unit_ref[unit] + x[6 + 2 * unit : 8 + 2 * unit]
            out.append(float(np.linalg.norm(pu[None, :] - pts, axis=1).sum()))
        return out

    def _root(self, x0: FloatArray, args: tuple[float, float, float | None]) -> FloatArray | None:
        """An equilibrium near ``x0``, judged by its residual alone: with a whole plate
        sliding (slip at fastening, seeds 253, 453, 653) the tangential Jacobian is nearly
        singular, and hybr reaches 3e-13 yet reports no progress; Levenberg-Marquardt
        is tried when hybr does not get there."""
        for method in ('hybr', 'lm'):
            sol = root(self.residual, x0, args=args, method=method, tol=1e-12)
            if float(np.max(np.abs(sol.fun))) < 1e-7:
                return np.asarray(sol.x, dtype=float)
        return None

    def _solve(self, torque: float, pretension: float, dt: float | None) -> FloatArray:
        """Equilibrium from the last one; a failed jump is retried as a continuation in
        the moment (the intermediate solutions only start the next solve)."""
        x = self._root(self.x, (torque, pretension, dt))
        if x is not None:
            return x
        t0 = self._last_torque
        for n in (4, 16, 64):
            xk: FloatArray | None = self.x
            for k in range(1, n + 1):
                assert xk is not None
                xk = self._root(xk, (t0 + (torque - t0) * k / n, pretension, dt))
                if xk is None:
                    break
            if xk is not None:
                return xk
        msg = f'Winkler truth: no equilibrium at moment {torque:.3f} N m, pretension {pretension} N'
        raise SolverError(msg)

    def fasten(self, pretension: float) -> None:
        """Belt lengths where the tension is ``pretension`` [N] at zero moment (the belts
        as constant forces; the paper's load-cell definition of pretension)."""
        if pretension in self._fastened:
            return
        self._constant = True
        try:
            try:
                x = self._solve(0.0, pretension, None)
            except SolverError:
                # a continuation in the pretension from a light fastening
                for k in range(1, 9):
                    self.x = self._solve(0.0, pretension * k / 8, None)
                x = self.x
        finally:
            self._constant = False
        self._fastened[pretension] = self._belt_lengths(x)

    def step(self, torque: float, pretension: float, dt: float | None) -> FloatArray:
        """Equilibrium at these inputs (``dt`` [s] since the last step; None: the first,
        fully relaxed); then the history is updated. Returns (3,) the metacarpal plate's
        rotation [rad] and reference-point translation [m] relative to its bone."""
        self.fasten(pretension)
        self.x = self._solve(torque, pretension, dt)
        self._last_torque = torque
        for g_i, g in enumerate(self.regions):
            _, _, fn, trial = self._region_forces(g_i, self.x, torque, dt)
            if 'interface_slip' in self.effects:
                cap = float(self.effects['interface_slip']['mu']) * fn
                over = np.abs(trial) > cap
                kt = SHEAR_RATIO * g.k0 * g.area
                # return mapping: the anchor moves so that the force sits at the bound
                self.slip[g_i][over] -= (np.sign(trial) * (np.abs(trial) - cap) / kt)[over]
            if 'viscoelastic_relaxation' in self.effects:
                d, th = self._pose(self.x, g.body)
                u = d[None, :] + self._rot(th, g.r) - g.r
                comp = -(u @ g.normal)
                if self.n_series:
                    comp = comp - self.x[10 + g_i]
                cp = _softplus(comp, BLEND_M)
                tau = float(self.effects['viscoelastic_relaxation']['tau_s'])
                a = math.inf if dt is None else dt / tau
                self.relax[g_i] = cp if math.isinf(a) else (self.relax[g_i] + a * cp) / (1.0 + a)
        return np.array([self.x[2], self.x[0], self.x[1]])

    @property
    def history(self) -> bool:
        return 'interface_slip' in self.effects or 'viscoelastic_relaxation' in self.effects

    def run(self, times: FloatArray, torque: FloatArray, pretension: FloatArray) -> FloatArray:
        """(n, 3) outputs at ``times`` (n,) [s] for inputs (n,) [N m] and (n,) [N], in order
        (the first from the relaxed steady state at zero moment, then stepped)."""
        self.step(0.0, float(pretension[0]), None)
        out = np.empty((len(times), 3))
        last: tuple[float, float] | None = None
        t_prev = float(times[0])
        for i, t in enumerate(times):
            key = (float(torque[i]), float(pretension[i]))
            if key == last and not self.history:
                out[i] = out[i - 1]
                continue
            out[i] = self.step(key[0], key[1], max(float(t) - t_prev, 1e-6) if i else None)
            last = key
            t_prev = float(t)
        return out
