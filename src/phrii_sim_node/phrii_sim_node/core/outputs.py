"""What a solve means to a user: attachment displacement relative to the bone,
per-site forces, pressure and contact state, strap tensions (paper §2.2.1)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .model import Model, Prepared, cached, contact_states, reference_in_bone
from .solvers import Equilibrium

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Estimate:
    """One estimate. Shapes: A attachments, U sites, S straps, d dimension."""

    translation: FloatArray  # (A, 3) attachment centroid displacement in its bone frame [m]
    rotation: FloatArray  # (A, 3) rotation vector in the bone frame [rad] (2D: z only)
    site_position: FloatArray  # (U, 3) site node position in the world (ground bone) frame [m]
    normal_force: FloatArray  # (U,) [N], >= 0
    tangential_force: FloatArray  # (U,) along the first tangent [N]
    pressure: FloatArray  # (U,) normal force over contact area [Pa]
    state: NDArray[np.int64]  # (U,) ContactState
    strap_tension: FloatArray  # (S,) max tension over each strap's segments [N]
    peak_pressure: float  # [Pa]

    def angle_deg(self, attachment: int = 0) -> float:
        """Rotation of an attachment about z, in degrees (for people)."""
        return float(np.degrees(self.rotation[attachment, 2]))


def _pad3(a: FloatArray) -> FloatArray:
    if a.shape[-1] == 3:
        return a
    out = np.zeros((*a.shape[:-1], 3))
    if a.ndim == 2:  # (n, d): per estimate, where the ellipsis costs as much as the copy
        out[:, : a.shape[1]] = a
    else:
        out[..., : a.shape[-1]] = a
    return out


def _rotation(ref: FloatArray, cur: FloatArray) -> FloatArray:
    """Best-fit rotation (Kabsch) from centred ``ref`` to ``cur`` points, as a rotation vector."""
    if ref.shape[1] == 2:
        cross = (ref[:, 0] * cur[:, 1] - ref[:, 1] * cur[:, 0]).sum()
        dot = (ref * cur).sum()
        return np.array([0.0, 0.0, np.arctan2(cross, dot)])
    H = ref.T @ cur
    U_, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U_.T))])
    R = Vt.T @ D @ U_.T
    angle = np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    if angle < 1e-12:
        return np.zeros(3)
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (
        2.0 * np.sin(angle)
    )
    return np.asarray(axis * angle)


def estimate(model: Model, eq: Equilibrium) -> Estimate:
    """Outputs of an equilibrium (or dynamic state)."""
    prep: Prepared | None = eq.prep
    assert prep is not None
    P = eq.q.reshape(-1, model.dim)
    f = eq.forces
    fin = eq.finished
    if fin is not None and fin.padded is not None:  # all of it, with the solve (warm_step)
        trans, rot, pos, fn, ft, peak = fin.padded
        return Estimate(trans, rot, pos, fn, ft, fin.pressure, fin.state, fin.strap_tension, peak)
    if fin is not None:  # the compiled kernel computed these with the solve (kernel.finish)
        if model.dim == 2:
            n_att = len(fin.rotation)
            trans = np.zeros((n_att, 3))
            trans[:, :2] = fin.translation
            rot = np.zeros((n_att, 3))
            rot[:, 2] = fin.rotation
        else:
            trans, rot = fin.translation.copy(), fin.rotation.copy()
        pressure, state, tension = fin.pressure, fin.state, fin.strap_tension
    else:
        if model.dim == 2:
            trans, rot = _attachments_2d(model, eq.q, prep)
        else:
            trans, rot = _attachments(model, P, prep)
        pressure = f.fn / model.site_area
        state = contact_states(model, f)
        tension = np.zeros(len(model.strap_names))
        if len(tension):
            t_seg = f.tension.tolist()
            for k, segs in enumerate(_strap_segments(model)):
                tension[k] = max((t_seg[s] for s in segs), default=0.0)
    return Estimate(
        translation=trans,
        rotation=rot,
        site_position=_pad3(P[model.site_node]),
        normal_force=f.fn.copy(),
        tangential_force=f.ft[:, 0].copy(),
        pressure=pressure,
        state=state,
        strap_tension=tension,
        peak_pressure=float(pressure.max(initial=0.0)),
    )


def _strap_segments(model: Model) -> list[list[int]]:
    seg_strap = model.seg_strap.tolist()
    return cached(
        model,
        b'strap_segments',
        lambda: [
            [s for s, k in enumerate(seg_strap) if k == a] for a in range(len(model.strap_names))
        ],
    )


def _attachments(model: Model, P: FloatArray, prep: Prepared) -> tuple[FloatArray, FloatArray]:
    """Centroid displacement and best-fit rotation of each attachment in its bone frame."""
    refs = reference_in_bone(model)
    n_att = len(model.attachment_names)
    trans = np.zeros((n_att, 3))
    rot = np.zeros((n_att, 3))
    for a, ids in enumerate(model.attachment_nodes):
        b = model.attachment_bone[a]
        cur = (P[ids] - prep.bone_o[b]) @ prep.bone_R[b]
        ref = refs[a]
        trans[a] = _pad3(cur.mean(axis=0) - ref.mean(axis=0))
        rot[a] = _rotation(ref - ref.mean(axis=0), cur - cur.mean(axis=0))
    return trans, rot


_Row = tuple[list[int], int, tuple[float, float], list[tuple[float, float]]]


def _attachment_rows(model: Model) -> list[_Row]:
    """Per attachment: node ids, bone, reference centroid and centred reference points."""
    refs = reference_in_bone(model)
    rows = []
    for a, ids in enumerate(model.attachment_nodes):
        mean = refs[a].mean(axis=0)
        rows.append(
            (
                [int(i) for i in ids],
                int(model.attachment_bone[a]),
                (float(mean[0]), float(mean[1])),
                [(float(x), float(y)) for x, y in refs[a] - mean],
            )
        )
    return rows


def _attachments_2d(model: Model, q: FloatArray, prep: Prepared) -> tuple[FloatArray, FloatArray]:
    """:func:`_attachments` for a 2D model in Python floats (a few nodes per attachment;
    tests check it equal to the general form)."""
    hit = cached(model, b'attachments_2d', lambda: _attachment_rows(model))
    Q = q.tolist()
    Rs = prep.bone_R.tolist()
    Os = prep.bone_o.tolist()
    n_att = len(hit)
    trans = np.zeros((n_att, 3))
    rot = np.zeros((n_att, 3))
    for a, (ids, b, (mx, my), ref_c) in enumerate(hit):
        (r00, r01), (r10, r11) = Rs[b]
        ox, oy = Os[b]
        cur = []
        for i in ids:
            x, y = Q[2 * i] - ox, Q[2 * i + 1] - oy
            cur.append((x * r00 + y * r10, x * r01 + y * r11))
        k = len(cur)
        cx = sum(c[0] for c in cur) / k
        cy = sum(c[1] for c in cur) / k
        cross = dot = 0.0
        for (rx, ry), (px, py) in zip(ref_c, cur, strict=True):
            px, py = px - cx, py - cy
            cross += rx * py - ry * px
            dot += rx * px + ry * py
        trans[a, 0], trans[a, 1] = cx - mx, cy - my
        rot[a, 2] = math.atan2(cross, dot)
    return trans, rot
