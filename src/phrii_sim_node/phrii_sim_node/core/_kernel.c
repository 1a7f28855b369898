/*
 * Compiled Newton kernel for the 2D and 3D PHRII network: the same equations as
 * model.evaluate and solvers._newton (forces, stiffness and damping
 * matrices, rigid links as distance constraints with Lagrange multipliers, trust
 * region and backtracking), in C so one warm-started solve costs microseconds
 * instead of the Python loop's hundreds.
 *
 * No numpy C API: arrays arrive through the buffer protocol, laid out by
 * phrii_sim_node.core.kernel (which also documents the layout). Tests check this
 * kernel equal to the numpy reference (test/core/test_backends.py).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    /* sizes */
    long n, U, S, B, NF, NM, m, d;
    long N, D; /* N = d n dof, D = N + m */
    /* int arrays */
    const long long *site_node, *nx_off, *tx_off, *seg_i, *seg_j, *bush_i, *bush_j;
    const long long *force_node, *mom_off, *mom_ids, *con_i, *con_j;
    /* static doubles */
    double w, blend, hardening, fsmooth, max_step;
    const double *nx, *ndk, *tx, *tdk, *tk0, *mu, *km, *cn, *ct, *seg_c, *bush_k, *bush_c,
        *bush_r0, *con_len, *mass, *mom_axis;
    /* per-call inputs */
    const double *anchor, *normal, *tangent, *thick, *slip, *relax, *fac, *pre, *fast_len,
        *seg_k, *force_vec, *tau, *q0, *v0;
    double dt; /* > 0: backward-Euler dynamic step, else static */
    int clip;  /* friction law: 1 the quasi-static clip (model.evaluate 'clip'), 0 'none' */
} Net;

static inline void ramp(double u, double w, double *r, double *s) {
    if (u <= -w) {
        *r = 0.0;
        *s = 0.0;
    } else if (u >= w) {
        *r = u;
        *s = 1.0;
    } else {
        double t = (u + w) * 0.5 / w;
        *r = w * t * t;
        *s = t;
    }
}

/* Forces F (N), K (N*N), optionally C (N*N) and per-site results at q (v: velocities or
 * NULL), in d = 2 or 3 dimensions. Mirrors model.evaluate line by line. Per-site results,
 * field-major: delta (U), fn (U), ft, f_trial, ut (U*(d-1) each, site-major). */
static inline __attribute__((always_inline)) void evaluate_d(const Net *z, const double *P,
                                                             const double *V, double *F,
                                                             double *K, double *C, double *site,
                                                             double *tension, const long d) {
    const long N = z->N, U = z->U, kd = d - 1;
    memset(F, 0, sizeof(double) * N);
    memset(K, 0, sizeof(double) * N * N);
    if (C) memset(C, 0, sizeof(double) * N * N);
    const double w = z->w;
    double *s_delta = site, *s_fn = site + U, *s_ft = site + 2 * U;
    double *s_tr = s_ft + kd * U, *s_ut = s_tr + kd * U;
    for (long u = 0; u < U; u++) {
        long i = (long)z->site_node[u];
        const double *nv = z->normal + d * u, *tv = z->tangent + d * kd * u;
        double rel[3], vs[3] = {0.0, 0.0, 0.0};
        for (long a = 0; a < d; a++) rel[a] = P[d * i + a] - z->anchor[d * u + a];
        double delta = z->thick[u];
        for (long a = 0; a < d; a++) delta -= nv[a] * rel[a];
        double f_el = 0.0, k_el = 0.0, r, s;
        for (long j = z->nx_off[u]; j < z->nx_off[u + 1]; j++) {
            ramp(delta - z->nx[j], w, &r, &s);
            if (s == 0.0 && r == 0.0) break;
            f_el += z->ndk[j] * r;
            k_el += z->ndk[j] * s;
        }
        double km = z->km[u];
        double fn_raw = f_el, kn = k_el, gr, gate;
        ramp(delta, w, &gr, &gate);
        double f_gated = 0.0; /* what the gate scales: Maxwell branch, normal damping */
        if (km != 0.0) {
            f_gated = km * (delta - z->relax[u]) * z->fac[u];
            fn_raw += gate * f_gated;
            kn += gate * km * z->fac[u];
        }
        if (V) {
            double vd = 0.0;
            for (long a = 0; a < d; a++) {
                vs[a] = V[d * i + a];
                vd -= nv[a] * vs[a];
            }
            fn_raw += gate * z->cn[u] * vd;
            f_gated += z->cn[u] * vd;
        }
        if (fabs(delta) < w) kn += 0.5 / w * f_gated; /* the gate moves with delta */
        int on = fn_raw > 0.0;
        double fn;
        if (on) {
            fn = fn_raw;
        } else {
            fn = 0.0;
            kn = 0.0;
        }
        /* model.shear_gate: no shear at a lifted site, continuous at lift-off */
        double g = on ? gate : 0.0, dg = (on && fabs(delta) < w) ? 0.5 / w : 0.0;
        double mu = z->mu[u];
        int clip = z->clip && isfinite(mu);
        double bnd = clip ? mu * fn : 0.0, wf = clip ? z->blend * bnd + z->fsmooth : 0.0;
        double mu_kn = clip ? mu * kn : 0.0;
        double blk[3][3], sa_k[2] = {0.0, 0.0};
        for (long a = 0; a < d; a++)
            for (long b = 0; b < d; b++) blk[a][b] = -kn * nv[a] * nv[b];
        for (long a = 0; a < d; a++) F[d * i + a] += fn * nv[a];
        for (long k = 0; k < kd; k++) {
            const double *tk = tv + d * k;
            double ut = -z->slip[kd * u + k], vt = 0.0;
            for (long a = 0; a < d; a++) {
                ut += tk[a] * rel[a];
                vt += tk[a] * vs[a];
            }
            double k0 = z->tk0[u];
            double f_tr = k0 * ut, k_tr = k0;
            for (long j = z->tx_off[u]; j < z->tx_off[u + 1]; j++) {
                double ra, sa, rb, sb;
                ramp(ut - z->tx[j], w, &ra, &sa);
                ramp(-ut - z->tx[j], w, &rb, &sb);
                f_tr += z->tdk[j] * (ra - rb);
                k_tr += z->tdk[j] * (sa + sb);
            }
            double ft, s_x, s_a;
            if (clip) {
                double ua = f_tr - bnd, ub = -f_tr - bnd;
                double ra, sa, rb, sb;
                ramp(ua, wf, &ra, &sa);
                ramp(ub, wf, &rb, &sb);
                ft = f_tr - ra + rb;
                double dwa = fabs(ua) < wf ? (ua + wf) / (2 * wf) - (ua + wf) * (ua + wf) / (4 * wf * wf)
                                           : 0.0;
                double dwb = fabs(ub) < wf ? (ub + wf) / (2 * wf) - (ub + wf) * (ub + wf) / (4 * wf * wf)
                                           : 0.0;
                s_x = 1.0 - sa - sb;
                s_a = sa - sb - z->blend * (dwa - dwb);
                ft += z->hardening * (f_tr - ft);
                s_x += z->hardening * (1.0 - s_x);
                s_a *= 1.0 - z->hardening;
            } else {
                ft = f_tr;
                s_x = 1.0;
                s_a = 0.0;
            }
            if (V) ft += z->ct[u] * vt;
            sa_k[k] = s_a;
            double ft_law = ft;
            ft *= g;
            for (long a = 0; a < d; a++) F[d * i + a] -= ft * tk[a];
            double kt = g * s_x * k_tr, cpl = g * s_a * mu_kn + ft_law * dg;
            for (long a = 0; a < d; a++)
                for (long b = 0; b < d; b++) blk[a][b] += -kt * tk[a] * tk[b] + cpl * tk[a] * nv[b];
            s_ft[kd * u + k] = ft;
            s_tr[kd * u + k] = f_tr;
            s_ut[kd * u + k] = ut;
        }
        for (long a = 0; a < d; a++)
            for (long b = 0; b < d; b++) K[(d * i + a) * N + d * i + b] += blk[a][b];
        s_delta[u] = delta;
        s_fn[u] = fn;
        if (C) {
            double cg = on ? gate * z->cn[u] : 0.0, ctu = g * z->ct[u];
            double mu_c = clip ? mu : 0.0; /* the bound mu Fn moves with the damping force */
            for (long a = 0; a < d; a++)
                for (long b = 0; b < d; b++) {
                    double v = -cg * nv[a] * nv[b];
                    for (long k = 0; k < kd; k++) {
                        v -= ctu * tv[d * k + a] * tv[d * k + b];
                        v += g * sa_k[k] * mu_c * cg * tv[d * k + a] * nv[b];
                    }
                    C[(d * i + a) * N + d * i + b] += v;
                }
        }
    }

    /* pairs (i, j) of nodes: dF_i/dp_i = -kb, dF_i/dp_j = +kb, F_j = -F_i */
    const long rr[4] = {0, 0, 1, 1}, cc[4] = {0, 1, 0, 1};
    const double sg[4] = {-1.0, 1.0, 1.0, -1.0};
    for (long s_ = 0; s_ < z->S; s_++) {
        long ij[2] = {(long)z->seg_i[s_], (long)z->seg_j[s_]};
        double dv[3], e[3], ln = 0.0;
        for (long a = 0; a < d; a++) {
            dv[a] = P[d * ij[1] + a] - P[d * ij[0] + a];
            ln += dv[a] * dv[a];
        }
        ln = sqrt(ln);
        for (long a = 0; a < d; a++) e[a] = dv[a] / ln;
        double k = z->seg_k[s_];
        double t_raw = z->pre[s_] + k * (ln - z->fast_len[s_]);
        if (V)
            for (long a = 0; a < d; a++) t_raw += z->seg_c[s_] * (V[d * ij[1] + a] - V[d * ij[0] + a]) * e[a];
        double t, slope;
        ramp(t_raw, z->fsmooth, &t, &slope);
        tension[s_] = t;
        for (long a = 0; a < d; a++) {
            F[d * ij[0] + a] += t * e[a];
            F[d * ij[1] + a] -= t * e[a];
        }
        double a1 = slope * k, a2 = t / ln, cs0 = slope * z->seg_c[s_];
        for (int q_ = 0; q_ < 4; q_++) {
            long r0 = ij[rr[q_]], c0 = ij[cc[q_]];
            for (long a = 0; a < d; a++)
                for (long b = 0; b < d; b++) {
                    double ee = e[a] * e[b];
                    K[(d * r0 + a) * N + d * c0 + b] += sg[q_] * (a1 * ee + a2 * ((a == b) - ee));
                    if (C) C[(d * r0 + a) * N + d * c0 + b] += sg[q_] * cs0 * ee;
                }
        }
    }

    for (long b_ = 0; b_ < z->B; b_++) {
        long ij[2] = {(long)z->bush_i[b_], (long)z->bush_j[b_]};
        double k = z->bush_k[b_], cb = z->bush_c[b_];
        for (long a = 0; a < d; a++) {
            double f = k * (P[d * ij[1] + a] - P[d * ij[0] + a] - z->bush_r0[d * b_ + a]);
            if (V) f += cb * (V[d * ij[1] + a] - V[d * ij[0] + a]);
            F[d * ij[0] + a] += f;
            F[d * ij[1] + a] -= f;
        }
        for (int q_ = 0; q_ < 4; q_++) {
            long r0 = ij[rr[q_]], c0 = ij[cc[q_]];
            for (long a = 0; a < d; a++) {
                K[(d * r0 + a) * N + d * c0 + a] += sg[q_] * k;
                if (C) C[(d * r0 + a) * N + d * c0 + a] += sg[q_] * cb;
            }
        }
    }

    for (long f_ = 0; f_ < z->NF; f_++) {
        long node = (long)z->force_node[f_];
        for (long a = 0; a < d; a++) F[d * node + a] += z->force_vec[d * f_ + a];
    }

    /* a pure couple on an attachment as nodal forces about its centroid (model.evaluate):
     * F_k = tau (a x r_k) / S, S = sum |a x r_l|^2; 2D: a = e_z */
    for (long e = 0; e < z->NM; e++) {
        double tau = z->tau[e];
        if (tau == 0.0) continue;
        long o = (long)z->mom_off[e], mm = (long)z->mom_off[e + 1] - o;
        const long long *ids = z->mom_ids + o;
        if (mm > 64) continue; /* guarded in Python: never reached */
        double cx[3][3] = {{0.0}}, proj[3][3] = {{0.0}};
        if (d == 2) {
            cx[0][1] = -1.0;
            cx[1][0] = 1.0;
            proj[0][0] = proj[1][1] = 1.0;
        } else {
            const double *ax0 = z->mom_axis + 3 * e;
            double nrm = sqrt(ax0[0] * ax0[0] + ax0[1] * ax0[1] + ax0[2] * ax0[2]);
            double ax[3] = {ax0[0] / nrm, ax0[1] / nrm, ax0[2] / nrm};
            cx[0][1] = -ax[2]; cx[0][2] = ax[1];
            cx[1][0] = ax[2];  cx[1][2] = -ax[0];
            cx[2][0] = -ax[1]; cx[2][1] = ax[0];
            for (long a = 0; a < 3; a++)
                for (long b = 0; b < 3; b++) proj[a][b] = (a == b) - ax[a] * ax[b];
        }
        double cen[3] = {0.0, 0.0, 0.0};
        for (long k = 0; k < mm; k++)
            for (long a = 0; a < d; a++) cen[a] += P[d * ids[k] + a];
        for (long a = 0; a < d; a++) cen[a] /= (double)mm;
        double rs[64][3], perp[64][3], ds[64][3], s_ = 0.0;
        for (long k = 0; k < mm; k++) {
            for (long a = 0; a < d; a++) rs[k][a] = P[d * ids[k] + a] - cen[a];
            for (long a = 0; a < d; a++) {
                perp[k][a] = 0.0;
                ds[k][a] = 0.0;
                for (long b = 0; b < d; b++) {
                    perp[k][a] += cx[a][b] * rs[k][b];
                    ds[k][a] += 2.0 * rs[k][b] * proj[b][a];
                }
                s_ += perp[k][a] * perp[k][a];
            }
        }
        for (long k = 0; k < mm; k++)
            for (long a = 0; a < d; a++) F[d * ids[k] + a] += tau * perp[k][a] / s_;
        double a1 = tau / s_, a2 = tau / (s_ * s_);
        for (long ia = 0; ia < mm; ia++) {
            long ka = (long)ids[ia];
            for (long ib = 0; ib < mm; ib++) {
                long kb = (long)ids[ib];
                double cn_ = (ia == ib ? 1.0 : 0.0) - 1.0 / (double)mm;
                for (long a = 0; a < d; a++)
                    for (long b = 0; b < d; b++)
                        K[(d * ka + a) * N + d * kb + b] +=
                            a1 * cn_ * cx[a][b] - a2 * perp[ia][a] * ds[ib][b];
            }
        }
    }
}

/* evaluate_d specialised for each dimension (the compiler unrolls the d-loops) */
static void evaluate(const Net *z, const double *P, const double *V, double *F, double *K,
                     double *C, double *site, double *tension) {
    if (z->d == 2)
        evaluate_d(z, P, V, F, K, C, site, tension, 2);
    else
        evaluate_d(z, P, V, F, K, C, site, tension, 3);
}

typedef struct {
    double *F, *K, *C, *site, *tension, *vv, *r, *A;
} Work;

/* Residual r (D) and, if A, the KKT matrix (D*D) at (q, lam); as solvers._newton. */
static void residual(const Net *z, const double *q, const double *lam, Work *wk, int jac) {
    const long N = z->N, D = z->D, m = z->m;
    const double *V = NULL;
    if (z->dt > 0.0) {
        for (long k = 0; k < N; k++) wk->vv[k] = (q[k] - z->q0[k]) / z->dt;
        V = wk->vv;
    }
    evaluate(z, q, V, wk->F, wk->K, V ? wk->C : NULL, wk->site, wk->tension);
    for (long k = 0; k < N; k++) {
        wk->r[k] = wk->F[k];
        if (V) wk->r[k] -= z->mass[k] * ((wk->vv[k] - z->v0[k]) / z->dt);
    }
    double *A = wk->A;
    if (jac) {
        memset(A, 0, sizeof(double) * D * D);
        for (long a = 0; a < N; a++) {
            for (long b = 0; b < N; b++) {
                double v = wk->K[a * N + b];
                if (V) v += wk->C[a * N + b] / z->dt;
                A[a * D + b] = v;
            }
            if (V) A[a * D + a] -= z->mass[a] / (z->dt * z->dt);
        }
    }
    const long d = z->d;
    for (long c = 0; c < m; c++) {
        long i = (long)z->con_i[c], j = (long)z->con_j[c];
        double L = z->con_len[c], dd = 0.0, gv[3];
        for (long a = 0; a < d; a++) {
            double dx = q[d * j + a] - q[d * i + a];
            gv[a] = dx / L;
            dd += dx * dx;
        }
        wk->r[N + c] = (dd - L * L) / (2.0 * L);
        for (long a = 0; a < d; a++) {
            wk->r[d * j + a] += gv[a] * lam[c];
            wk->r[d * i + a] -= gv[a] * lam[c];
        }
        if (jac) {
            for (long a = 0; a < d; a++) {
                A[(d * j + a) * D + N + c] = gv[a];
                A[(d * i + a) * D + N + c] = -gv[a];
                A[(N + c) * D + d * j + a] = gv[a];
                A[(N + c) * D + d * i + a] = -gv[a];
            }
            double h = lam[c] / L;
            for (long a = 0; a < d; a++) {
                A[(d * i + a) * D + d * i + a] += h;
                A[(d * j + a) * D + d * j + a] += h;
                A[(d * i + a) * D + d * j + a] -= h;
                A[(d * j + a) * D + d * i + a] -= h;
            }
        }
    }
}

static double res_norm(const Net *z, const double *r) {
    double a = 0.0, b = 0.0;
    for (long k = 0; k < z->N; k++) a = fmax(a, fabs(r[k]));
    for (long k = z->N; k < z->D; k++) b = fmax(b, fabs(r[k]));
    /* NaN propagates like numpy's max */
    for (long k = 0; k < z->D; k++)
        if (isnan(r[k])) return NAN;
    return fmax(a, 1e3 * b);
}

/* LU factorisation of A (D*D) in place with partial pivoting (the row swaps kept in piv;
 * the multipliers below the diagonal); 0 ok, 1 singular. lu_apply then solves for any b. */
static int lu_factor(double *A, long D, long *piv) {
    for (long k = 0; k < D; k++) {
        long p = k;
        double best = fabs(A[k * D + k]);
        for (long i = k + 1; i < D; i++)
            if (fabs(A[i * D + k]) > best) {
                best = fabs(A[i * D + k]);
                p = i;
            }
        if (best == 0.0) return 1;
        piv[k] = p;
        if (p != k)
            for (long c = 0; c < D; c++) {
                double t = A[k * D + c];
                A[k * D + c] = A[p * D + c];
                A[p * D + c] = t;
            }
        double inv = 1.0 / A[k * D + k];
        for (long i = k + 1; i < D; i++) {
            double f = A[i * D + k] * inv;
            A[i * D + k] = f;
            if (f == 0.0) continue;
            for (long c = k + 1; c < D; c++) A[i * D + c] -= f * A[k * D + c];
        }
    }
    return 0;
}

static void lu_apply(const double *LU, long D, const long *piv, double *b) {
    /* the swaps first: L's rows are stored as permuted by all of them */
    for (long k = 0; k < D; k++) {
        double t = b[k];
        b[k] = b[piv[k]];
        b[piv[k]] = t;
    }
    for (long k = 0; k < D; k++)
        for (long i = k + 1; i < D; i++) b[i] -= LU[i * D + k] * b[k];
    for (long k = D - 1; k >= 0; k--) {
        double s = b[k];
        for (long c = k + 1; c < D; c++) s -= LU[k * D + c] * b[c];
        b[k] = s / LU[k * D + k];
    }
}

/* Solve A x = b in place (A destroyed, x in b); partial pivoting. 0 ok, 1 singular. */
static int lu_solve(double *A, double *b, long D, long *piv) {
    if (lu_factor(A, D, piv)) return 1;
    lu_apply(A, D, piv, b);
    return 0;
}

typedef struct {
    Py_buffer b;
    int held;
} Buf;

static int take(PyObject *o, Buf *x, int writable, Py_ssize_t need, const char *what) {
    if (PyObject_GetBuffer(o, &x->b, (writable ? PyBUF_WRITABLE : 0) | PyBUF_C_CONTIGUOUS) < 0)
        return -1;
    x->held = 1;
    if (x->b.len < need) {
        PyErr_Format(PyExc_ValueError, "kernel: buffer %s too short (%zd < %zd bytes)", what,
                     x->b.len, need);
        return -1;
    }
    return 0;
}

/* Release the buffers of bf[0..n) that were taken. */
static void release(Buf *bf, int n) {
    for (int k = 0; k < n; k++)
        if (bf[k].held) PyBuffer_Release(&bf[k].b);
}

/* Point each of dst[0..n) at consecutive runs of len[k] doubles from p; returns the end. */
static const double *unpack(const double *p, const double **dst[], const long len[], long n) {
    for (long k = 0; k < n; k++) {
        *dst[k] = p;
        p += len[k];
    }
    return p;
}

/* Doubles in one per-call input buffer (kernel._inputs). */
static Py_ssize_t input_len(const Net *z) {
    const long d = z->d, kd = d - 1;
    return (2 * d + d * kd + kd + 3) * z->U + 3 * z->S + d * z->NF + z->NM + 2 * z->N + 1;
}

/* Offsets of the slip and relaxation states in an input buffer (after anchor, normal,
 * tangent and thickening). */
static long slip_offset(const Net *z) { return (2 * z->d + z->d * (z->d - 1) + 1) * z->U; }

/* Point the per-call inputs at one input buffer p. */
static void bind_inputs(Net *z, const double *p) {
    const long d = z->d, kd = d - 1, U = z->U, N = z->N;
    const double **dst[] = {&z->anchor, &z->normal, &z->tangent, &z->thick, &z->slip,
                            &z->relax,  &z->fac,    &z->pre,     &z->fast_len, &z->seg_k,
                            &z->force_vec, &z->tau, &z->q0,      &z->v0};
    const long len[] = {d * U, d * U, d * kd * U, U,         kd * U, U, U,
                        z->S,  z->S,  z->S,       d * z->NF, z->NM,  N, N};
    z->dt = unpack(p, dst, len, (long)(sizeof(len) / sizeof(len[0])))[0];
}

/* The network and per-call inputs from the ints, stat and inp buffers (o[0..2], held in
 * bf[0..2]); -1 with an exception set when a buffer is short. */
static int load_net(PyObject **o, Buf *bf, Net *z) {
    memset(z, 0, sizeof(*z));
    z->clip = 1;
    if (take(o[0], &bf[0], 0, 8 * 8, "ints") < 0) return -1;
    const long long *I = (const long long *)bf[0].b.buf;
    z->n = (long)I[0];
    z->U = (long)I[1];
    z->S = (long)I[2];
    z->B = (long)I[3];
    z->NF = (long)I[4];
    z->NM = (long)I[5];
    z->m = (long)I[6];
    z->d = (long)I[7];
    if (z->d != 2 && z->d != 3) {
        PyErr_SetString(PyExc_ValueError, "kernel: dimension must be 2 or 3");
        return -1;
    }
    z->N = z->d * z->n;
    z->D = z->N + z->m;
    const long N = z->N, U = z->U;
    {
        const long long *p = I + 8;
        z->site_node = p; p += U;
        z->nx_off = p; p += U + 1;
        z->tx_off = p; p += U + 1;
        z->seg_i = p; p += z->S;
        z->seg_j = p; p += z->S;
        z->bush_i = p; p += z->B;
        z->bush_j = p; p += z->B;
        z->force_node = p; p += z->NF;
        z->mom_off = p; p += z->NM + 1;
        z->mom_ids = p; p += z->mom_off[z->NM];
        z->con_i = p; p += z->m;
        z->con_j = p; p += z->m;
        Py_ssize_t need = (Py_ssize_t)(p - I) * 8;
        if (bf[0].b.len < need) {
            PyErr_SetString(PyExc_ValueError, "kernel: ints layout too short");
            return -1;
        }
        for (long e = 0; e < z->NM; e++)
            if (z->mom_off[e + 1] - z->mom_off[e] > 64) {
                PyErr_SetString(PyExc_ValueError, "kernel: a moment acts on more than 64 nodes");
                return -1;
            }
    }
    long nxn = (long)z->nx_off[U], txn = (long)z->tx_off[U];
    const long d = z->d;
    Py_ssize_t nstat = 5 + 2 * nxn + 2 * txn + 5 * U + z->S + (2 + d) * z->B + z->m + N + 3 * z->NM;
    if (take(o[1], &bf[1], 0, 8 * nstat, "stat") < 0) return -1;
    {
        const double *p = (const double *)bf[1].b.buf;
        z->w = p[0];
        z->blend = p[1];
        z->hardening = p[2];
        z->fsmooth = p[3];
        z->max_step = p[4];
        p += 5;
        const double **dst[] = {&z->nx,    &z->ndk,    &z->tx,     &z->tdk,     &z->tk0,
                                &z->mu,    &z->km,     &z->cn,     &z->ct,      &z->seg_c,
                                &z->bush_k, &z->bush_c, &z->bush_r0, &z->con_len, &z->mass,
                                &z->mom_axis};
        const long len[] = {nxn, nxn, txn, txn, U,   U,   U,     U,
                            U,   z->S, z->B, z->B, d * z->B, z->m, N, 3 * z->NM};
        unpack(p, dst, len, (long)(sizeof(len) / sizeof(len[0])));
    }
    if (take(o[2], &bf[2], 0, 8 * input_len(z), "inp") < 0) return -1;
    bind_inputs(z, (const double *)bf[2].b.buf);
    return 0;
}

/* Newton's work space: two states (current, trial) of r and A, the step, trial q/lam. */
typedef struct {
    double *mem, *step, *qn, *ln;
    long *piv;
    Work cur, tri;
} Solver;

/* Work space for z, writing F, K, C, per-site fields and tensions of the last evaluated
 * point into the given arrays; -1 (MemoryError set) when out of memory. */
static int solver_init(Solver *s, const Net *z, double *F, double *K, double *C, double *site,
                       double *tension) {
    const long N = z->N, D = z->D;
    size_t per = (size_t)(D + D * D);
    s->mem = (double *)malloc(sizeof(double) * (2 * per + 3 * D + N));
    s->piv = (long *)malloc(sizeof(long) * (size_t)(D > 0 ? D : 1));
    if (!s->mem || !s->piv) {
        PyErr_NoMemory();
        return -1;
    }
    double *r0 = s->mem, *A0 = r0 + D, *r1 = A0 + D * D, *A1 = r1 + D;
    s->step = A1 + D * D;
    s->qn = s->step + D;
    s->ln = s->qn + N;
    Work cur = {F, K, C, site, tension, s->ln + D, r0, A0};
    s->cur = cur;
    s->tri = cur;
    s->tri.r = r1;
    s->tri.A = A1;
    return 0;
}

static void solver_free(Solver *s) {
    free(s->mem);
    free(s->piv);
}

/* Newton from (q, lam), both updated in place, as solvers._newton; the status (0
 * converged, 1 iteration limit, 2 singular, 3 non-finite step, 4 diverged), the
 * iterations and max |r[:N]| at the last point (on failure: the residual norm Newton
 * judged, forces and 1e3 x constraints). Needs no Python (GIL released). */
static int newton_core(const Net *z, Solver *s, double *q, double *lam, double tol,
                       long max_iter, int *it_out, double *rmax_out) {
    const long N = z->N, D = z->D;
    Work *cur = &s->cur, *tri = &s->tri;
    double *step = s->step, *qn = s->qn, *ln = s->ln;
    int status = 0, it = 0;
    residual(z, q, lam, cur, 1);
    double norm = res_norm(z, cur->r);
    if (!isfinite(norm)) status = 4;
    while (status == 0 && norm > tol) {
        if (it >= max_iter) {
            status = 1;
            break;
        }
        for (long k = 0; k < D; k++) step[k] = -cur->r[k];
        memcpy(tri->A, cur->A, sizeof(double) * D * D); /* keep cur.A intact */
        if (lu_solve(tri->A, step, D, s->piv)) {
            status = 2;
            break;
        }
        int finite = 1;
        for (long k = 0; k < D; k++)
            if (!isfinite(step[k])) finite = 0;
        if (!finite) {
            status = 3;
            break;
        }
        double biggest = 0.0;
        for (long k = 0; k < N; k++) biggest = fmax(biggest, fabs(step[k]));
        double alpha = biggest > 0 ? fmin(1.0, z->max_step / biggest) : 1.0;
        double n_new;
        for (;;) {
            for (long k = 0; k < N; k++) qn[k] = q[k] + alpha * step[k];
            for (long k = 0; k < z->m; k++) ln[k] = lam[k] + alpha * step[N + k];
            residual(z, qn, ln, tri, 1);
            n_new = res_norm(z, tri->r);
            if (n_new < norm || alpha < 1e-4) break;
            alpha *= 0.5;
        }
        memcpy(q, qn, sizeof(double) * N);
        memcpy(lam, ln, sizeof(double) * z->m);
        double *t;
        t = cur->r; cur->r = tri->r; tri->r = t;
        t = cur->A; cur->A = tri->A; tri->A = t;
        norm = n_new;
        it++;
        if (!isfinite(norm)) {
            status = 4;
            break;
        }
    }
    /* F, K, C, site, tension hold the last evaluated point, which is the accepted one;
     * on failure the residual reported is the norm Newton judged (as the reference says) */
    double rmax = 0.0;
    for (long k = 0; k < N; k++) rmax = fmax(rmax, fabs(cur->r[k]));
    *it_out = it;
    *rmax_out = status == 0 ? rmax : norm;
    return status;
}

/* newton(ints, stat, inp, q, lam, F, K, C, site, tension, tol, max_iter)
 *   -> (status, iterations, max |r[:N]|)
 * status 0 converged, 1 iteration limit, 2 singular, 3 non-finite step, 4 diverged. */
static PyObject *py_newton(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *o[10];
    double tol;
    long max_iter;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOdl", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6],
                          &o[7], &o[8], &o[9], &tol, &max_iter))
        return NULL;
    Buf bf[10];
    memset(bf, 0, sizeof(bf));
    PyObject *ret = NULL;
    Solver sv = {0};
    Net z;
    if (load_net(o, bf, &z) < 0) goto done;
    const long N = z.N, U = z.U;
    if (take(o[3], &bf[3], 1, 8 * N, "q") < 0) goto done;
    if (take(o[4], &bf[4], 1, 8 * z.m, "lam") < 0) goto done;
    if (take(o[5], &bf[5], 1, 8 * N, "F") < 0) goto done;
    if (take(o[6], &bf[6], 1, 8 * N * N, "K") < 0) goto done;
    if (take(o[7], &bf[7], 1, 8 * N * N, "C") < 0) goto done;
    if (take(o[8], &bf[8], 1, 8 * (2 + 3 * (z.d - 1)) * U, "site") < 0) goto done;
    if (take(o[9], &bf[9], 1, 8 * z.S, "tension") < 0) goto done;
    double *q = (double *)bf[3].b.buf, *lam = (double *)bf[4].b.buf;
    if (solver_init(&sv, &z, (double *)bf[5].b.buf, (double *)bf[6].b.buf,
                    (double *)bf[7].b.buf, (double *)bf[8].b.buf, (double *)bf[9].b.buf) < 0)
        goto done;
    int status, it;
    double rmax;
    Py_BEGIN_ALLOW_THREADS
    status = newton_core(&z, &sv, q, lam, tol, max_iter, &it, &rmax);
    Py_END_ALLOW_THREADS
    ret = Py_BuildValue("iid", status, it, rmax);
done:
    for (int k = 0; k < 10; k++)
        if (bf[k].held) PyBuffer_Release(&bf[k].b);
    solver_free(&sv);
    return ret;
}

/* forces(ints, stat, inp, q, v, clip, F, K, C, site, tension) -> None: model.evaluate at
 * (q, v) (v None: static, C not written) with the friction law ``clip`` (1 'clip', 0 'none'),
 * the Jacobians always; what simulate's right-hand side needs. */
static PyObject *py_forces(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *o[11];
    int clip;
    if (!PyArg_ParseTuple(args, "OOOOOpOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &clip, &o[6],
                          &o[7], &o[8], &o[9], &o[10]))
        return NULL;
    Buf bf[11];
    memset(bf, 0, sizeof(bf));
    PyObject *ret = NULL;
    Net z;
    if (load_net(o, bf, &z) < 0) goto done;
    z.clip = clip;
    const long N = z.N, U = z.U;
    int dyn = o[4] != Py_None;
    if (take(o[3], &bf[3], 0, 8 * N, "q") < 0) goto done;
    if (dyn && take(o[4], &bf[4], 0, 8 * N, "v") < 0) goto done;
    if (take(o[6], &bf[6], 1, 8 * N, "F") < 0) goto done;
    if (take(o[7], &bf[7], 1, 8 * N * N, "K") < 0) goto done;
    if (take(o[8], &bf[8], 1, 8 * N * N, "C") < 0) goto done;
    if (take(o[9], &bf[9], 1, 8 * (2 + 3 * (z.d - 1)) * U, "site") < 0) goto done;
    if (take(o[10], &bf[10], 1, 8 * z.S, "tension") < 0) goto done;
    evaluate(&z, (const double *)bf[3].b.buf, dyn ? (const double *)bf[4].b.buf : NULL,
             (double *)bf[6].b.buf, (double *)bf[7].b.buf, dyn ? (double *)bf[8].b.buf : NULL,
             (double *)bf[9].b.buf, (double *)bf[10].b.buf);
    Py_INCREF(Py_None);
    ret = Py_None;
done:
    for (int k = 0; k < 11; k++)
        if (bf[k].held) PyBuffer_Release(&bf[k].b);
    return ret;
}

/* Site u's elastic tangential force and slope at displacement x (the odd curve). */
static void odd_curve(const Net *z, long u, double x, double *f, double *k) {
    double k0 = z->tk0[u];
    *f = k0 * x;
    *k = k0;
    for (long j = z->tx_off[u]; j < z->tx_off[u + 1]; j++) {
        double ra, sa, rb, sb;
        ramp(x - z->tx[j], z->w, &ra, &sa);
        ramp(-x - z->tx[j], z->w, &rb, &sb);
        *f += z->tdk[j] * (ra - rb);
        *k += z->tdk[j] * (sa + sb);
    }
}

/* finish(ints, stat, inp, site, q, aints, astat, bone, out): what follows a converged
 * solve, as solvers._update_history and outputs.estimate do it in Python: the history
 * update (Maxwell states, slip return-mapped to the friction bound), contact states,
 * pressures, each attachment's pose in its bone frame and each strap's tension.
 *   site:  newton's per-site fields (5U) followed by its segment tensions (S)
 *   aints: A, n_straps, per attachment (bone, k, k node ids), seg_strap (S)
 *   astat: site areas (U), per attachment (reference centroid x, y, k centred points)
 *   bone:  per bone R00 R01 R10 R11 ox oy
 *   out:   slip (U), relax (U), state (U), pressure (U), trans (2A), rot (A), tension */
/* Checks the aints layout (attachment rows, then seg_strap) against the network; the
 * number of bones it names and of astat doubles after the site areas, or -1 with an
 * exception set. */
static int check_attachments(const Net *z, const Buf *ab, long *nbones, long *nref) {
    const long long *ai = (const long long *)ab->b.buf;
    const long A = (long)ai[0];
    Py_ssize_t pos = 2, len = ab->b.len / 8;
    int bad = 0;
    *nbones = 0;
    *nref = 0;
    for (long a = 0; a < A && !bad; a++) {
        if (pos + 2 > len || ai[pos] < 0 || ai[pos + 1] < 1 || pos + 2 + ai[pos + 1] > len) {
            bad = 1;
            break;
        }
        for (long i = 0; i < ai[pos + 1]; i++)
            if (ai[pos + 2 + i] < 0 || ai[pos + 2 + i] >= z->n) bad = 1;
        if (ai[pos] + 1 > *nbones) *nbones = (long)ai[pos] + 1;
        *nref += z->d + z->d * ai[pos + 1];
        pos += 2 + ai[pos + 1];
    }
    if (bad || pos + z->S > len) {
        PyErr_SetString(PyExc_ValueError, "kernel: aints layout too short or out of range");
        return -1;
    }
    return 0;
}

/* Doubles finish writes: slip (U (d - 1)), relax, state, pressure (U each), trans (d A),
 * rot (A in 2D, 3A in 3D), strap tensions. */
static long finish_len(const Net *z, const long long *ai) {
    const long A = (long)ai[0];
    return (z->d + 2) * z->U + (z->d == 2 ? 3 * A : 6 * A) + (long)ai[1];
}

/* Doubles per bone in finish's bone buffer: R (d x d, row-major), then the origin (d). */
static long bone_len(const Net *z) { return z->d * z->d + z->d; }

/* The unit eigenvector of the largest eigenvalue of the symmetric 4x4 M (cyclic Jacobi;
 * M is overwritten). */
static void sym4_top(double M[4][4], double v[4]) {
    double V[4][4] = {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}, {0, 0, 0, 1}};
    for (int sweep = 0; sweep < 50; sweep++) {
        double off = 0.0, diag = 0.0;
        for (int p = 0; p < 4; p++) {
            diag += M[p][p] * M[p][p];
            for (int r = p + 1; r < 4; r++) off += M[p][r] * M[p][r];
        }
        if (off <= 1e-32 * diag || off == 0.0) break;
        for (int p = 0; p < 4; p++)
            for (int r = p + 1; r < 4; r++) {
                if (M[p][r] == 0.0) continue;
                double th = (M[r][r] - M[p][p]) / (2.0 * M[p][r]);
                double t = copysign(1.0, th) / (fabs(th) + sqrt(th * th + 1.0));
                double c = 1.0 / sqrt(t * t + 1.0), sn = t * c;
                for (int k = 0; k < 4; k++) {
                    double a = M[k][p], b = M[k][r];
                    M[k][p] = c * a - sn * b;
                    M[k][r] = sn * a + c * b;
                }
                for (int k = 0; k < 4; k++) {
                    double a = M[p][k], b = M[r][k];
                    M[p][k] = c * a - sn * b;
                    M[r][k] = sn * a + c * b;
                }
                for (int k = 0; k < 4; k++) {
                    double a = V[k][p], b = V[k][r];
                    V[k][p] = c * a - sn * b;
                    V[k][r] = sn * a + c * b;
                }
            }
    }
    int top = 0;
    for (int i = 1; i < 4; i++)
        if (M[i][i] > M[top][top]) top = i;
    for (int k = 0; k < 4; k++) v[k] = V[k][top];
}

/* Best-fit rotation taking the centred points ref (k x 3) to cur (k x 3), as outputs._rotation
 * gives it (Kabsch): here by Horn's quaternion, then the same rotation-vector formula. */
static void best_rotation_3d(const double *ref, const double *cur, long k, double *rv) {
    double S[3][3] = {{0}};
    for (long i = 0; i < k; i++)
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < 3; b++) S[a][b] += ref[3 * i + a] * cur[3 * i + b];
    double M[4][4] = {
        {S[0][0] + S[1][1] + S[2][2], S[1][2] - S[2][1], S[2][0] - S[0][2], S[0][1] - S[1][0]},
        {S[1][2] - S[2][1], S[0][0] - S[1][1] - S[2][2], S[0][1] + S[1][0], S[2][0] + S[0][2]},
        {S[2][0] - S[0][2], S[0][1] + S[1][0], -S[0][0] + S[1][1] - S[2][2], S[1][2] + S[2][1]},
        {S[0][1] - S[1][0], S[2][0] + S[0][2], S[1][2] + S[2][1], -S[0][0] - S[1][1] + S[2][2]},
    };
    double v[4];
    sym4_top(M, v);
    double w = v[0], x = v[1], y = v[2], zq = v[3];
    double R[3][3] = {
        {w * w + x * x - y * y - zq * zq, 2 * (x * y - w * zq), 2 * (x * zq + w * y)},
        {2 * (x * y + w * zq), w * w - x * x + y * y - zq * zq, 2 * (y * zq - w * x)},
        {2 * (x * zq - w * y), 2 * (y * zq + w * x), w * w - x * x - y * y + zq * zq},
    };
    double cth = (R[0][0] + R[1][1] + R[2][2] - 1.0) / 2.0;
    double angle = acos(cth < -1.0 ? -1.0 : (cth > 1.0 ? 1.0 : cth));
    if (angle < 1e-12) {
        rv[0] = rv[1] = rv[2] = 0.0;
        return;
    }
    double sc = angle / (2.0 * sin(angle));
    rv[0] = (R[2][1] - R[1][2]) * sc;
    rv[1] = (R[0][2] - R[2][0]) * sc;
    rv[2] = (R[1][0] - R[0][1]) * sc;
}

/* The attachment poses (outputs._attachments, outputs._attachments_2d): centroid
 * displacement and best-fit rotation of each attachment in its bone frame (bone, per bone:
 * R d x d, then its origin): the angle in 2D, the rotation vector in 3D. */
static void poses(long d, const double *q, const long long *ai, const double *ref,
                  const double *bone, double *trans, double *rot) {
    enum { SMALL = 48 }; /* node coordinates held on the stack (16 nodes in 3D) */
    const long A = (long)ai[0], nr = d == 2 ? 1 : 3;
    long pos = 2;
    for (long a = 0; a < A; a++) {
        long b = (long)ai[pos], k = (long)ai[pos + 1];
        const long long *ids = ai + pos + 2;
        const double *R = bone + (d * d + d) * b, *o = R + d * d;
        double small[SMALL];
        double *cur = d * k <= SMALL ? small : (double *)malloc(sizeof(double) * d * (size_t)k);
        double c[3] = {0.0, 0.0, 0.0};
        for (long i = 0; i < k; i++)
            for (long j = 0; j < d; j++) {
                double v = 0.0;
                for (long m = 0; m < d; m++) v += (q[d * ids[i] + m] - o[m]) * R[d * m + j];
                if (cur) cur[d * i + j] = v;
                c[j] += v;
            }
        for (long j = 0; j < d; j++) {
            c[j] /= (double)k;
            trans[d * a + j] = c[j] - ref[j];
        }
        if (cur) {
            for (long i = 0; i < k; i++)
                for (long j = 0; j < d; j++) cur[d * i + j] -= c[j];
            if (d == 2) {
                double cross = 0.0, dot = 0.0;
                for (long i = 0; i < k; i++) {
                    double px = cur[2 * i], py = cur[2 * i + 1];
                    double rx = ref[2 + 2 * i], ry = ref[3 + 2 * i];
                    cross += rx * py - ry * px;
                    dot += rx * px + ry * py;
                }
                rot[a] = atan2(cross, dot);
            } else {
                best_rotation_3d(ref + 3, cur, k, rot + 3 * a);
            }
            if (cur != small) free(cur);
        } else {
            for (long j = 0; j < nr; j++) rot[nr * a + j] = NAN;
        }
        ref += d + d * k;
        pos += 2 + k;
    }
}

/* finish's work (see py_finish) on checked layouts, 2D or 3D; no Python needed. */
static void finish_core(const Net *z, const double *site, const double *q, const long long *ai,
                        const double *as, const double *bone, double *out) {
    const long U = z->U, S = z->S, A = (long)ai[0], NS = (long)ai[1], kd = z->d - 1;
    const double *delta = site, *fn = site + U, *trial = site + (2 + kd) * U;
    const double *ut = site + (2 + 2 * kd) * U;
    double *slip = out, *relax = out + kd * U, *state = relax + U, *press = state + U;
    double *trans = press + U, *rot = trans + z->d * A, *tens = rot + (z->d == 2 ? A : 3 * A);
    for (long u = 0; u < U; u++) {
        relax[u] = z->relax[u] + (fmax(delta[u], 0.0) - z->relax[u]) * (1.0 - z->fac[u]);
        /* model.friction_bound: 0 at a lifted site, whose spring returns to rest */
        double bound = fn[u] > 0.0 ? (isfinite(z->mu[u]) ? z->mu[u] * fn[u] : INFINITY) : 0.0;
        double most = 0.0; /* the largest trial component, for the contact state */
        for (long c = 0; c < kd; c++) {
            long j = kd * u + c;
            slip[j] = z->slip[j];
            if (fabs(trial[j]) > most) most = fabs(trial[j]);
            if (fabs(trial[j]) > bound) {
                /* displacement at which the elastic tangential force equals the bound */
                double force = copysign(bound, trial[j]), x = force / z->tk0[u];
                for (int it = 0; it < 50; it++) {
                    double f, k;
                    odd_curve(z, u, x, &f, &k);
                    double step = (f - force) / k;
                    x -= step;
                    if (fabs(step) < 1e-15) break;
                }
                slip[j] += ut[j] - x;
            }
        }
        if (fn[u] <= 0.0 || delta[u] < 0.0)
            state[u] = 1.0; /* ContactState.LIFTED_OFF */
        else if (most > bound + 1e-12)
            state[u] = 2.0; /* SLIPPING */
        else
            state[u] = 0.0; /* IN_CONTACT */
        press[u] = fn[u] / as[u];
    }
    poses(z->d, q, ai, as + U, bone, trans, rot);
    long pos = 2;
    for (long a = 0; a < A; a++) pos += 2 + (long)ai[pos + 1];
    const long long *seg_strap = ai + pos;
    const double *tension = site + (2 + 3 * kd) * U;
    for (long k = 0; k < NS; k++) tens[k] = 0.0;
    for (long g = 0; g < S; g++) {
        long k = (long)seg_strap[g];
        if (k >= 0 && k < NS) tens[k] = fmax(tens[k], tension[g]);
    }
}

/* finish(ints, stat, inp, site, q, aints, astat, bone, out): what follows a converged
 * solve, as solvers._update_history and outputs.estimate do it in Python: the history
 * update (Maxwell states, slip return-mapped to the friction bound), contact states,
 * pressures, each attachment's pose in its bone frame and each strap's tension.
 *   site:  newton's per-site fields (5U) followed by its segment tensions (S)
 *   aints: A, n_straps, per attachment (bone, k, k node ids), seg_strap (S)
 *   astat: site areas (U), per attachment (reference centroid x, y, k centred points)
 *   bone:  per bone R00 R01 R10 R11 ox oy
 *   out:   slip (U), relax (U), state (U), pressure (U), trans (2A), rot (A), tension */
static PyObject *py_finish(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *o[9];
    if (!PyArg_ParseTuple(args, "OOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6],
                          &o[7], &o[8]))
        return NULL;
    Buf bf[9];
    memset(bf, 0, sizeof(bf));
    PyObject *ret = NULL;
    Net z;
    long nbones, nref;
    if (load_net(o, bf, &z) < 0) goto done;
    if (take(o[3], &bf[3], 0, 8 * ((2 + 3 * (z.d - 1)) * z.U + z.S), "site") < 0) goto done;
    if (take(o[4], &bf[4], 0, 8 * z.N, "q") < 0) goto done;
    if (take(o[5], &bf[5], 0, 8 * 2, "aints") < 0) goto done;
    if (check_attachments(&z, &bf[5], &nbones, &nref) < 0) goto done;
    const long long *ai = (const long long *)bf[5].b.buf;
    if (take(o[6], &bf[6], 0, 8 * (z.U + nref), "astat") < 0) goto done;
    if (take(o[7], &bf[7], 0, 8 * bone_len(&z) * nbones, "bone") < 0) goto done;
    if (take(o[8], &bf[8], 1, 8 * finish_len(&z, ai), "out") < 0) goto done;
    finish_core(&z, (const double *)bf[3].b.buf, (const double *)bf[4].b.buf, ai,
                (const double *)bf[6].b.buf, (const double *)bf[7].b.buf, (double *)bf[8].b.buf);
    ret = Py_None;
    Py_INCREF(ret);
done:
    for (int k = 0; k < 9; k++)
        if (bf[k].held) PyBuffer_Release(&bf[k].b);
    return ret;
}

/* What slip sub-steps need (gap.runner.solve_sequence's loop): the torque-driven inputs
 * of every row and how they enter (model.input_loads), the Maxwell time constants, and the
 * sub-step length. */
typedef struct {
    long nc, NM, T;
    const long long *mcol, *tcol; /* moment / thickening entries: columns of useq */
    const double *msign, *tgain, *tau, *fac_sub;
    double slip_dt; /* <= 0: no sub-steps in C */
    const double *useq, *times;
    const long long *group;
} Steps;

/* Overwrite an input buffer's thickening and moments with those of the torque inputs uk
 * (model.input_loads) and its Maxwell factor with fac. */
static void load_inputs(const Net *z, const Steps *st, const double *uk, const double *fac,
                        double *inp) {
    const long d = z->d, kd = d - 1, U = z->U;
    const long o_thick = (2 * d + d * kd) * U, o_fac = o_thick + (2 + kd) * U;
    const long o_tau = o_fac + U + 3 * z->S + d * z->NF;
    double torque = 0.0;
    for (long j = 0; j < st->T; j++) torque += fabs(uk[st->tcol[j]]);
    for (long u = 0; u < U; u++) inp[o_thick + u] = st->tgain[u] * torque;
    for (long e = 0; e < st->NM; e++) inp[o_tau + e] = st->msign[e] * uk[st->mcol[e]];
    memcpy(inp + o_fac, fac, sizeof(double) * U);
}

/* The history of a finished row carried into an input buffer (gap.runner.carried_history). */
static void carry(const Net *z, const double *prev, double *inp) {
    const long U = z->U, so = slip_offset(z);
    memcpy(inp + so, prev, sizeof(double) * U); /* slip (2D: one per site) */
    for (long u = 0; u < U; u++) {
        double r = prev[U + u];
        inp[so + U + u] = r < 0.0 ? 0.0 : r;
    }
}

static int slips(const double *out, long U) {
    for (long u = 0; u < U; u++)
        if (out[2 * U + u] == 2.0) return 1; /* ContactState.SLIPPING */
    return 0;
}

/* Doubles of warm_step's buffer after the input buffer: q (N), lam (m), newton's F, K, C,
 * site fields and tensions, finish's outputs, then the estimate as outputs.Estimate holds
 * it: translation and rotation (3A each, 2D padded: x, y, 0 and 0, 0, angle), site
 * positions (3U, padded), normal force (U), tangential force along the first tangent (U)
 * and the peak pressure (1). */
static Py_ssize_t warm_len(const Net *z, const long long *ai) {
    const long N = z->N, U = z->U, A = (long)ai[0];
    return N + z->m + N + 2 * N * N + (2 + 3 * (z->d - 1)) * U + z->S + finish_len(z, ai) +
           6 * A + 5 * U + 1;
}

/* warm_step(ints, stat, inp, aints, astat, bone, loads_i, loads_d, u, slip, relax, dt,
 *           q_last, lam_last, q_prev, lam_prev, s, tol, max_iter, buf)
 *   -> (status, iterations, max force residual)
 * One warm-started static solve of the live estimator (estimator.Estimator.step, quasi-
 * static) in one call: a copy of the input buffer inp (solvers._static_inputs' template)
 * gets the torque terms of the inputs u (model.input_loads), the history (slip, relax)
 * and the Maxwell factor of a step of dt [s] (solvers.relax_factor; infinite:
 * relaxed); Newton starts from q_last + s (q_last - q_prev) (the same for lam; s = 0: from
 * q_last, the *_prev may be None); when it converges, finish and the estimate follow.
 *   loads_i: NM, T, moment input columns (NM), thickening input columns (T)
 *   loads_d: moment signs (NM), thickening gains (U), Maxwell tau (U)
 *   buf:     the input buffer (input_len), then warm_len doubles (see there), written;
 *            past newton's outputs only after convergence (status 0). */
static PyObject *py_warm_step(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *o[20];
    double dt, s, tol;
    long max_iter;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOdOOOOddlO", &o[0], &o[1], &o[2], &o[3], &o[4],
                          &o[5], &o[6], &o[7], &o[8], &o[9], &o[10], &dt, &o[12], &o[13],
                          &o[14], &o[15], &s, &tol, &max_iter, &o[19]))
        return NULL;
    Net z;
    Solver sv = {0};
    long nbones, nref;
    PyObject *ret = NULL;
    Buf bf[20];
    memset(bf, 0, sizeof(bf));
    if (load_net(o, bf, &z) < 0) goto done;
    const long N = z.N, U = z.U, m = z.m, d = z.d, kd = d - 1;
    if (take(o[3], &bf[3], 0, 8 * 2, "aints") < 0) goto done;
    if (check_attachments(&z, &bf[3], &nbones, &nref) < 0) goto done;
    const long long *ai = (const long long *)bf[3].b.buf;
    const long A = (long)ai[0];
    if (take(o[4], &bf[4], 0, 8 * (U + nref), "astat") < 0) goto done;
    if (take(o[5], &bf[5], 0, 8 * bone_len(&z) * nbones, "bone") < 0) goto done;
    if (take(o[6], &bf[6], 0, 8 * 2, "loads_i") < 0) goto done;
    const long long *li = (const long long *)bf[6].b.buf;
    const long NM = (long)li[0], T = (long)li[1];
    if (NM != z.NM || T < 0 || bf[6].b.len < 8 * (2 + NM + T)) {
        PyErr_SetString(PyExc_ValueError, "kernel: loads_i does not fit the network");
        goto done;
    }
    if (take(o[7], &bf[7], 0, 8 * (NM + 2 * U), "loads_d") < 0) goto done;
    if (take(o[8], &bf[8], 0, 0, "u") < 0) goto done;
    const long nu = (long)(bf[8].b.len / 8);
    for (long k = 0; k < NM + T; k++)
        if (li[2 + k] < 0 || li[2 + k] >= nu) {
            PyErr_SetString(PyExc_ValueError, "kernel: an input column out of range");
            goto done;
        }
    if (take(o[9], &bf[9], 0, 8 * kd * U, "slip") < 0) goto done;
    if (take(o[10], &bf[10], 0, 8 * U, "relax") < 0) goto done;
    if (take(o[12], &bf[12], 0, 8 * N, "q_last") < 0) goto done;
    if (take(o[13], &bf[13], 0, 8 * m, "lam_last") < 0) goto done;
    if (s != 0.0) {
        if (take(o[14], &bf[14], 0, 8 * N, "q_prev") < 0) goto done;
        if (take(o[15], &bf[15], 0, 8 * m, "lam_prev") < 0) goto done;
    }
    const Py_ssize_t n_inp = input_len(&z);
    if (take(o[19], &bf[19], 1, 8 * (n_inp + warm_len(&z, ai)), "buf") < 0) goto done;
    double *inp = (double *)bf[19].b.buf, *q = inp + n_inp, *lam = q + N, *F = lam + m;
    double *K = F + N, *C = K + N * N, *site = C + N * N, *tension = site + (2 + 3 * kd) * U;
    double *fin = tension + z.S, *est = fin + finish_len(&z, ai);
    const double *ud = (const double *)bf[8].b.buf, *ld = (const double *)bf[7].b.buf;
    memcpy(inp, bf[2].b.buf, sizeof(double) * n_inp);
    {
        /* the Maxwell factor (solvers.relax_factor), then the torque terms */
        const double *tau = ld + NM + U;
        double fac[U > 0 ? U : 1];
        for (long u = 0; u < U; u++)
            fac[u] = isinf(dt) ? 0.0 : 1.0 / (1.0 + dt / tau[u]);
        Steps st;
        memset(&st, 0, sizeof(st));
        st.NM = NM;
        st.T = T;
        st.mcol = li + 2;
        st.tcol = li + 2 + NM;
        st.msign = ld;
        st.tgain = ld + NM;
        load_inputs(&z, &st, ud, fac, inp);
    }
    memcpy(inp + slip_offset(&z), bf[9].b.buf, sizeof(double) * kd * U);
    memcpy(inp + slip_offset(&z) + kd * U, bf[10].b.buf, sizeof(double) * U);
    bind_inputs(&z, inp);
    {
        const double *ql = (const double *)bf[12].b.buf, *ll = (const double *)bf[13].b.buf;
        if (s != 0.0) {
            const double *qp = (const double *)bf[14].b.buf, *lp = (const double *)bf[15].b.buf;
            for (long k = 0; k < N; k++) q[k] = ql[k] + s * (ql[k] - qp[k]);
            for (long k = 0; k < m; k++) lam[k] = ll[k] + s * (ll[k] - lp[k]);
        } else {
            memcpy(q, ql, sizeof(double) * N);
            memcpy(lam, ll, sizeof(double) * m);
        }
    }
    if (solver_init(&sv, &z, F, K, C, site, tension) < 0) goto done;
    int status, it;
    double rmax;
    const double *as = (const double *)bf[4].b.buf, *bone = (const double *)bf[5].b.buf;
    Py_BEGIN_ALLOW_THREADS
    status = newton_core(&z, &sv, q, lam, tol, max_iter, &it, &rmax);
    if (status == 0) {
        finish_core(&z, site, q, ai, as, bone, fin);
        const double *press = fin + (kd + 2) * U, *trans = press + U, *rot = trans + d * A;
        double *tr3 = est, *rot3 = tr3 + 3 * A, *pos3 = rot3 + 3 * A, *fn = pos3 + 3 * U;
        double *ft = fn + U, *peak = ft + U;
        for (long a = 0; a < A; a++)
            for (long c = 0; c < 3; c++) {
                tr3[3 * a + c] = c < d ? trans[d * a + c] : 0.0;
                rot3[3 * a + c] = d == 3 ? rot[3 * a + c] : (c == 2 ? rot[a] : 0.0);
            }
        for (long u = 0; u < U; u++) {
            for (long c = 0; c < 3; c++) pos3[3 * u + c] = c < d ? q[d * z.site_node[u] + c] : 0.0;
            fn[u] = site[U + u];
            ft[u] = site[2 * U + kd * u];
        }
        /* the highest pressure, at least 0 (numpy's max with initial=0: NaN propagates) */
        *peak = 0.0;
        for (long u = 0; u < U; u++) {
            if (isnan(press[u])) {
                *peak = NAN;
                break;
            }
            if (press[u] > *peak) *peak = press[u];
        }
    }
    Py_END_ALLOW_THREADS
    ret = Py_BuildValue("iid", status, it, rmax);
done:
    solver_free(&sv);
    release(bf, 20);
    return ret;
}

/* sequence(ints, stat, aints, astat, inp, bone, warm_q, warm_lam, sub, tol, max_iter,
 *          Q, LAM, OUT, start, steps_i, steps_d, useq, times, group) -> (row, status)
 * Static 2D solves of rows start.. of a quasi-static sequence, each as newton followed by
 * finish, warm-started from warm_q/warm_lam (None: no warm start) and then from the row
 * before, with that row's history carried (its Maxwell states held at zero compression or
 * more: gap.runner.carried_history). Row start - 1 of Q, LAM, OUT must hold a solved row.
 *   inp:  (groups, input_len) an input buffer per group; the kernel writes each row's
 *         torque terms (model.input_loads), Maxwell factor and history into a copy
 *   bone: (groups, 6 x bones) the bone poses of each group, as finish takes them
 *   sub:  (n,) nonzero where the step into the row is longer than 1.5 slip sub-steps
 *   Q (n, N), LAM (n, m), OUT (n, finish_len): written row by row
 *   steps_i: nc, NM, T, moment columns (NM), thickening columns (T)
 *   steps_d: slip_dt, moment signs (NM), thickening gains (U), Maxwell tau (U), the
 *            Maxwell factor of one sub-step (U)
 *   useq (n, nc): the torque-driven inputs of each row; times (n); group (n): each row's
 *            group (rows of one group differ only in those inputs)
 * While the row before slips, the step into a marked row is taken in sub-steps of slip_dt
 * (inputs interpolated, each from the sub-step before, no warm start), as
 * gap.runner.solve_sequence takes them; between rows of two groups that is left to Python.
 * Returns (n, 0) when every row is solved, else the first row it did not solve and why:
 * the Newton status of its last start, or -1 when that row's sub-steps are Python's. */
static PyObject *py_sequence(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *o[19];
    double tol;
    long max_iter, start;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOdlOOOlOOOOO", &o[0], &o[1], &o[10], &o[11], &o[2],
                          &o[12], &o[3], &o[4], &o[5], &tol, &max_iter, &o[6], &o[7], &o[8],
                          &start, &o[13], &o[14], &o[15], &o[16], &o[17]))
        return NULL;
    Buf bf[19];
    memset(bf, 0, sizeof(bf));
    PyObject *ret = NULL;
    Solver sv = {0};
    double *work = NULL;
    Net z;
    Steps st;
    long nbones, nref, row = 0;
    int status = 0;
    /* load_net takes o[0..2]; o[2] (one buffer per group) is checked for one here */
    if (load_net(o, bf, &z) < 0) goto done;
    if (z.d != 2) {
        PyErr_SetString(PyExc_ValueError, "kernel: sequence covers 2D networks");
        goto done;
    }
    const long N = z.N, m = z.m, U = z.U;
    const Py_ssize_t ninp = input_len(&z);
    const long ng = (long)(bf[2].b.len / (8 * ninp));
    if (take(o[16], &bf[16], 0, 0, "times") < 0) goto done;
    const long n = (long)(bf[16].b.len / 8);
    if (take(o[10], &bf[10], 0, 8 * 2, "aints") < 0) goto done;
    if (check_attachments(&z, &bf[10], &nbones, &nref) < 0) goto done;
    const long long *ai = (const long long *)bf[10].b.buf;
    const long nout = finish_len(&z, ai);
    if (take(o[11], &bf[11], 0, 8 * (U + nref), "astat") < 0) goto done;
    if (take(o[12], &bf[12], 0, 8 * 6 * nbones * ng, "bone") < 0) goto done;
    int warm = o[3] != Py_None;
    if (warm && take(o[3], &bf[3], 0, 8 * N * n, "warm_q") < 0) goto done;
    if (warm && take(o[4], &bf[4], 0, 8 * m * n, "warm_lam") < 0) goto done;
    if (take(o[5], &bf[5], 0, n, "sub") < 0) goto done;
    if (take(o[6], &bf[6], 1, 8 * N * n, "Q") < 0) goto done;
    if (take(o[7], &bf[7], 1, 8 * m * n, "LAM") < 0) goto done;
    if (take(o[8], &bf[8], 1, 8 * nout * n, "OUT") < 0) goto done;
    if (take(o[13], &bf[13], 0, 8 * 3, "steps_i") < 0) goto done;
    {
        const long long *si = (const long long *)bf[13].b.buf;
        st.nc = (long)si[0];
        st.NM = (long)si[1];
        st.T = (long)si[2];
        if (st.NM != z.NM || st.T < 0 || st.nc < 0 ||
            bf[13].b.len < 8 * (3 + st.NM + st.T)) {
            PyErr_SetString(PyExc_ValueError, "kernel: steps_i layout does not fit the network");
            goto done;
        }
        st.mcol = si + 3;
        st.tcol = si + 3 + st.NM;
        for (long j = 0; j < st.NM + st.T; j++)
            if (st.mcol[j] < 0 || st.mcol[j] >= st.nc) {
                PyErr_SetString(PyExc_ValueError, "kernel: steps_i column out of range");
                goto done;
            }
    }
    if (take(o[14], &bf[14], 0, 8 * (1 + st.NM + 3 * U), "steps_d") < 0) goto done;
    {
        const double *sd = (const double *)bf[14].b.buf;
        st.slip_dt = sd[0];
        st.msign = sd + 1;
        st.tgain = st.msign + st.NM;
        st.tau = st.tgain + U;
        st.fac_sub = st.tau + U;
    }
    if (take(o[15], &bf[15], 0, 8 * st.nc * n, "useq") < 0) goto done;
    if (take(o[17], &bf[17], 0, 8 * n, "group") < 0) goto done;
    st.useq = (const double *)bf[15].b.buf;
    st.times = (const double *)bf[16].b.buf;
    st.group = (const long long *)bf[17].b.buf;
    for (long i = 0; i < n; i++)
        if (st.group[i] < 0 || st.group[i] >= ng) {
            PyErr_Format(PyExc_ValueError, "kernel: sequence row %ld in group %lld of %ld", i,
                         st.group[i], ng);
            goto done;
        }
    if (start < 1 || start > n) {
        PyErr_Format(PyExc_ValueError, "kernel: sequence start %ld outside 1..%ld", start, n);
        goto done;
    }
    /* per row: its input buffer, F, K, C, site fields and tensions (finish reads the last
     * two as one run), a sub-step's state (q, lam, finished outputs), its torque inputs and
     * the last step's Maxwell factor */
    const long nsite = (2 + 3 * (z.d - 1)) * U;
    work = (double *)malloc(sizeof(double) * (ninp + N + 2 * N * N + nsite + z.S + N + m +
                                              2 * nout + st.nc + U + 1));
    if (!work) {
        PyErr_NoMemory();
        goto done;
    }
    double *inp = work, *F = inp + ninp, *K = F + N, *C = K + N * N, *site = C + N * N;
    double *tension = site + nsite;
    double *qs = tension + z.S, *ls = qs + N, *os = ls + m, *ofin = os + nout, *uk = ofin + nout;
    double *fac = uk + st.nc;
    if (solver_init(&sv, &z, F, K, C, site, tension) < 0) goto done;
    const double *inp_all = (const double *)bf[2].b.buf, *bone = (const double *)bf[12].b.buf;
    const double *wq = warm ? (const double *)bf[3].b.buf : NULL;
    const double *wl = warm ? (const double *)bf[4].b.buf : NULL;
    const unsigned char *sub = (const unsigned char *)bf[5].b.buf;
    double *Q = (double *)bf[6].b.buf, *LAM = (double *)bf[7].b.buf, *OUT = (double *)bf[8].b.buf;
    const double *as = (const double *)bf[11].b.buf;
    row = n;
    Py_BEGIN_ALLOW_THREADS
    for (long i = start; i < n; i++) {
        const double *prev = OUT + nout * (i - 1);
        const double *qp = Q + N * (i - 1), *lp = LAM + m * (i - 1);
        const double *tmpl = inp_all + ninp * st.group[i];
        const double *bone_i = bone + 6 * nbones * st.group[i];
        const double *ui = st.useq + st.nc * i;
        int it;
        double rmax;
        double t = st.times[i], t_prev = st.times[i - 1];
        memcpy(inp, tmpl, sizeof(double) * ninp);
        if (sub[i] && slips(prev, U)) {
            if (!(st.slip_dt > 0.0) || st.group[i] != st.group[i - 1]) {
                row = i;
                status = -1;
                break;
            }
            /* sub-steps towards row i while the contact slips (solve_sequence's loop) */
            memcpy(uk, st.useq + st.nc * (i - 1), sizeof(double) * st.nc);
            memcpy(qs, qp, sizeof(double) * N);
            memcpy(ls, lp, sizeof(double) * m);
            memcpy(os, prev, sizeof(double) * nout);
            status = 0;
            while (t - t_prev > 1.5 * st.slip_dt && slips(os, U)) {
                double frac = st.slip_dt / (t - t_prev);
                for (long c = 0; c < st.nc; c++) uk[c] = uk[c] + (ui[c] - uk[c]) * frac;
                load_inputs(&z, &st, uk, st.fac_sub, inp);
                carry(&z, os, inp);
                bind_inputs(&z, inp);
                status = newton_core(&z, &sv, qs, ls, tol, max_iter, &it, &rmax);
                if (status != 0) break;
                finish_core(&z, site, qs, ai, as, bone_i, ofin);
                memcpy(os, ofin, sizeof(double) * nout);
                t_prev += st.slip_dt;
            }
            if (status != 0) {
                row = i;
                break;
            }
            /* then the step into row i from the last sub-step, over what is left */
            prev = os;
            qp = qs;
            lp = ls;
        }
        /* the row's own torque terms and its step's Maxwell factor (solvers.relax_factor) */
        double dt = t - t_prev > 0.0 ? t - t_prev : 0.0;
        for (long u = 0; u < U; u++) fac[u] = 1.0 / (1.0 + dt / st.tau[u]);
        load_inputs(&z, &st, ui, fac, inp);
        carry(&z, prev, inp);
        bind_inputs(&z, inp);
        double *q = Q + N * i, *lam = LAM + m * i;
        status = 1;
        for (int g = warm ? 0 : 1; g < 2 && status != 0; g++) {
            memcpy(q, g == 0 ? wq + N * i : qp, sizeof(double) * N);
            memcpy(lam, g == 0 ? wl + m * i : lp, sizeof(double) * m);
            status = newton_core(&z, &sv, q, lam, tol, max_iter, &it, &rmax);
        }
        if (status != 0) {
            row = i;
            break;
        }
        finish_core(&z, site, q, ai, as, bone_i, OUT + nout * i);
    }
    Py_END_ALLOW_THREADS
    ret = Py_BuildValue("li", row, status);
done:
    for (int k = 0; k < 19; k++)
        if (bf[k].held) PyBuffer_Release(&bf[k].b);
    solver_free(&sv);
    free(work);
    return ret;
}

/* ---- design batch ---- */
/* The batched design solver's rigid-plate Newton (design/batched.py, _residual,
 * _jacobian, _gate_step and _solve_chunk), one configuration ("member") at a time: the
 * same residual (net force and moment on the plate about its centroid), the same
 * iteration (Newton with the shear gate's slope where a site is in the lift-off band, the
 * structured step as fall-back, at most PB_HALVINGS halvings, stalled when no step lowers
 * the residual or the plate turns past the tilt limit). The numpy path stays the
 * reference; test/design/test_batched.py holds the two equal. Per site u at reference
 * offset r (rho = R r): compression delta = r . (e_y - R^T e_y) - c_y, normal force
 * fn(delta) >= 0 along +y, tangential spring -kt g(delta) P (c + rho - r) with the core's
 * shear gate g (model.shear_gate: the ramp's slope where fn > 0, else 0). */

#define PB_HALVINGS 6
/* per-site scratch lives on the stack (5 U doubles per member) */
#define PB_MAX_SITES 4096

typedef struct {
    long U, J, E;  /* sites, breakpoints per curve (>= 1), couples */
    double w, tol, length, cos_tilt;
    const double *r, *I0, *axes; /* r[3U], I0[9] row-major, axes[3E] */
    const double *rr;             /* r r^T per site, lower triangle (xx, yx, yy, zx, zy, zz) */
} PlateShared;

typedef struct {
    const double *x, *dk, *kt, *ld; /* x, dk [U J] breakpoints, slope increments; kt[U];
                                       ld: load force[3], g[9] (g[k][j]), tau[E], scale */
    double t0, tr[3], trr[9]; /* sum kt, sum kt r, sum kt r r^T: every spring engaged */
} PlateMember;

static inline void pb_cross(const double *a, const double *b, double *o) {
    o[0] = a[1] * b[2] - a[2] * b[1];
    o[1] = a[2] * b[0] - a[0] * b[2];
    o[2] = a[0] * b[1] - a[1] * b[0];
}

static inline void pb_mv(const double *R, const double *v, double *o) {
    for (int i = 0; i < 3; i++) o[i] = R[3 * i] * v[0] + R[3 * i + 1] * v[1] + R[3 * i + 2] * v[2];
}

/* A member's state (c, R) and what its residual summed over sites, in the plate's
 * reference frame (r the sites' reference offsets): a0 = sum fn, a = sum fn r; n0 = sum kn,
 * nr = sum kn r, nrr = sum kn r r^T (kn = d fn / d delta); t0 = sum kg, tr = sum kg r,
 * trr = sum kg r r^T (kg = kt g, the springs as the gate leaves them); band: a site in
 * the lift-off band (the gate's slope nonzero). As batched._residual's site sums. */
typedef struct {
    double c[3], R[9], res[6], nrm;
    double a0, a[3], n0, nr[3], nrr[9], t0, tr[3], trr[9];
    int band;
    double *fn, *delta; /* the sites' normal forces and compressions (U each) */
} PlatePoint;

/* p takes t's state; t keeps p's site buffers for its next trial */
static inline void pb_take(PlatePoint *p, PlatePoint *t) {
    double *fn = p->fn, *delta = p->delta;
    *p = *t;
    t->fn = fn;
    t->delta = delta;
}

static inline double pb_delta(const double *r, const double *R, const double *c) {
    return r[0] * -R[3] + r[1] * (1.0 - R[4]) + r[2] * -R[5] - c[1]; /* r.(e_y - R^T e_y) - c_y */
}

/* The site's normal force and its slope (no tension: lift-off), and the gate (the core's
 * model.shear_gate: the ramp's slope where fn > 0, else 0) and its slope. */
static inline void pb_site(const PlateShared *s, const PlateMember *m, long u, double delta,
                           double *fn, double *kn, double *g, double *dg) {
    const long J = s->J;
    const double w = s->w;
    double rr, ss, f = 0.0, k = 0.0;
    for (long j = 0; j < J; j++) {
        ramp(delta - m->x[u * J + j], w, &rr, &ss);
        f += m->dk[u * J + j] * rr;
        k += m->dk[u * J + j] * ss;
    }
    *fn = f > 0.0 ? f : 0.0; /* no tension: lift-off */
    *kn = f > 0.0 ? k : 0.0;
    *g = *dg = 0.0;
    if (*fn > 0.0) {
        ramp(delta, w, &rr, g);
        if (fabs(delta) < w) *dg = 0.5 / w;
    }
}

static inline void pb_rmr(const double *R, const double *A, double *RA, double *RAR) {
    /* RA = R A, RAR = R A R^T (A symmetric 3 x 3) */
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            RA[3 * i + j] = R[3 * i] * A[j] + R[3 * i + 1] * A[3 + j] + R[3 * i + 2] * A[6 + j];
    if (!RAR) return;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            RAR[3 * i + j] =
                RA[3 * i] * R[3 * j] + RA[3 * i + 1] * R[3 * j + 1] + RA[3 * i + 2] * R[3 * j + 2];
}

/* e_k x-products used below: (v x e_x, v x e_y, v x e_z) */
static inline void pb_xe(const double *v, int k, double *o) {
    double e[3] = {0.0, 0.0, 0.0};
    e[k] = 1.0;
    pb_cross(v, e, o);
}

/* The residual (net force and moment on the plate about its centroid) at p->c, p->R, its
 * norm, and the site sums for pb_jac. With fn/delta, the sites' normal forces and
 * compressions. */
/* sum_u w_u r_u (3) and sum_u w_u r_u r_u^T (9) added into v, vv (lower triangle) */
static inline void pb_sums(const PlateShared *s, long u, double wt, double *v, double *vv) {
    const double *r = s->r + 3 * u, *q = s->rr + 6 * u;
    v[0] += wt * r[0];
    v[1] += wt * r[1];
    v[2] += wt * r[2];
    vv[0] += wt * q[0];
    vv[3] += wt * q[1];
    vv[4] += wt * q[2];
    vv[6] += wt * q[3];
    vv[7] += wt * q[4];
    vv[8] += wt * q[5];
}

static inline void pb_mirror(double *vv) {
    vv[1] = vv[3];
    vv[2] = vv[6];
    vv[5] = vv[7];
}

/* The springs' sums with every one engaged (gate 1): a member in firm contact uses them as
 * they are (batched._Sys's kts, ktr, ktrr). */
static void pb_springs(const PlateShared *s, PlateMember *m) {
    m->t0 = 0.0;
    memset(m->tr, 0, sizeof m->tr);
    memset(m->trr, 0, sizeof m->trr);
    for (long u = 0; u < s->U; u++) {
        m->t0 += m->kt[u];
        pb_sums(s, u, m->kt[u], m->tr, m->trr);
    }
    pb_mirror(m->trr);
}

/* The residual (net force and moment on the plate about its centroid) at p->c, p->R, its
 * norm, the site sums for pb_jac, and the sites' normal forces and compressions. */
static void pb_eval(const PlateShared *s, const PlateMember *m, PlatePoint *p) {
    const double *c = p->c, *R = p->R;
    double kg[s->U];
    int firm = 1; /* every gate 1 */
    p->a0 = p->n0 = 0.0;
    for (int i = 0; i < 3; i++) p->a[i] = p->nr[i] = 0.0;
    for (int i = 0; i < 9; i++) p->nrr[i] = 0.0;
    p->band = 0;
    for (long u = 0; u < s->U; u++) {
        const double *r = s->r + 3 * u;
        const double delta = pb_delta(r, R, c);
        double fn, kn, g, dg;
        pb_site(s, m, u, delta, &fn, &kn, &g, &dg);
        p->fn[u] = fn;
        p->delta[u] = delta;
        kg[u] = m->kt[u] * g;
        firm &= g == 1.0;
        p->band |= dg != 0.0;
        p->a0 += fn;
        p->a[0] += fn * r[0];
        p->a[1] += fn * r[1];
        p->a[2] += fn * r[2];
        p->n0 += kn;
        pb_sums(s, u, kn, p->nr, p->nrr);
    }
    pb_mirror(p->nrr);
    if (firm) {
        p->t0 = m->t0;
        memcpy(p->tr, m->tr, sizeof p->tr);
        memcpy(p->trr, m->trr, sizeof p->trr);
    } else { /* the gate releases the springs of sites near or past lift-off */
        p->t0 = 0.0;
        memset(p->tr, 0, sizeof p->tr);
        memset(p->trr, 0, sizeof p->trr);
        for (long u = 0; u < s->U; u++) {
            p->t0 += kg[u];
            pb_sums(s, u, kg[u], p->tr, p->trr);
        }
        pb_mirror(p->trr);
    }
    double Rtr[3], Ra[3], Rtrr[9], Q[9], t[3];
    pb_mv(R, p->tr, Rtr);
    pb_mv(R, p->a, Ra);
    pb_rmr(R, p->trr, Rtrr, Q);
    double *res = p->res;
    /* forces: the loads, the normal forces, the springs -kg P (c + rho - r) */
    res[0] = m->ld[0] - (p->t0 * c[0] + Rtr[0] - p->tr[0]);
    res[1] = m->ld[1] + p->a0;
    res[2] = m->ld[2] - (p->t0 * c[2] + Rtr[2] - p->tr[2]);
    /* moments: (R sum fn r) x e_y; the springs: -(R tr) x P c + (Q e_y) x e_y +
     * sum_{j = x, z} (R trr)_j x e_j; the force loads sum_k (R g_k) x e_k */
    const double Pc[3] = {c[0], 0.0, c[2]}, Qy[3] = {Q[1], Q[4], Q[7]};
    double M[3];
    pb_xe(Ra, 1, M);
    pb_cross(Rtr, Pc, t);
    for (int i = 0; i < 3; i++) M[i] -= t[i];
    pb_xe(Qy, 1, t);
    for (int i = 0; i < 3; i++) M[i] += t[i];
    for (int j = 0; j < 3; j += 2) {
        const double col[3] = {Rtrr[j], Rtrr[3 + j], Rtrr[6 + j]};
        pb_xe(col, j, t);
        for (int i = 0; i < 3; i++) M[i] += t[i];
    }
    for (int k = 0; k < 3; k++) {
        double Rg[3];
        pb_mv(R, m->ld + 3 + 3 * k, Rg);
        pb_xe(Rg, k, t);
        for (int i = 0; i < 3; i++) M[i] += t[i];
    }
    /* the core's couples tau I a / (a^T I a), I = R I0 R^T */
    for (long e = 0; e < s->E; e++) {
        const double *ax = s->axes + 3 * e;
        double bv[3], h[3], Ia[3];
        for (int i = 0; i < 3; i++) bv[i] = R[i] * ax[0] + R[3 + i] * ax[1] + R[6 + i] * ax[2];
        pb_mv(s->I0, bv, h);
        const double sa = bv[0] * h[0] + bv[1] * h[1] + bv[2] * h[2];
        pb_mv(R, h, Ia);
        for (int i = 0; i < 3; i++) M[i] += m->ld[12 + e] / sa * Ia[i];
    }
    double nf = 0.0, nm = 0.0;
    for (int i = 0; i < 3; i++) {
        res[3 + i] = M[i];
        nf = fmax(nf, fabs(res[i]));
        nm = fmax(nm, fabs(M[i]));
    }
    nm /= s->length;
    p->nrm = nf > nm ? nf : nm;
}

/* The structured Jacobian (6 x 6 row-major; columns: translation, left rotation increment
 * dphi, d rho = dphi x rho) at an evaluated point, as batched._jacobian; with the gate's
 * slope (the rank-one terms of batched._gate_step) added into Jg when p->band. */
static void pb_jac(const PlateShared *s, const PlateMember *m, const PlatePoint *p, double *Js,
                   double *Jg) {
    const double *c = p->c, *R = p->R;
    double Rtr[3], Rn[3], Ra[3], Rtrr[9], Q[9], Rnrr[9], N[9];
    pb_mv(R, p->tr, Rtr);
    pb_mv(R, p->nr, Rn);
    pb_mv(R, p->a, Ra);
    pb_rmr(R, p->trr, Rtrr, Q);
    pb_rmr(R, p->nrr, Rnrr, N);
    memset(Js, 0, 36 * sizeof(double));
#define JS(i, j) Js[6 * (i) + (j)]
    /* force rows */
    JS(0, 0) = JS(2, 2) = -p->t0;
    JS(1, 1) = -p->n0;
    JS(0, 4) = -Rtr[2];
    JS(0, 5) = Rtr[1];
    JS(2, 3) = -Rtr[1];
    JS(2, 4) = Rtr[0];
    JS(1, 3) = Rn[2];
    JS(1, 5) = -Rn[0];
    /* moment rows, translation: normal sum kn s dc_y (s = e_y x rho), springs -[R tr]x P */
    JS(3, 1) += Rn[2];
    JS(5, 1) += -Rn[0];
    JS(4, 0) -= Rtr[2]; /* -(v x e_x) = (0, -v_z, v_y) */
    JS(5, 0) += Rtr[1];
    JS(3, 2) -= Rtr[1]; /* -(v x e_z) = (-v_y, v_x, 0) */
    JS(4, 2) += Rtr[0];
    /* moment rows, rotation: the arm turning, sum rho f^T - (f . rho) I */
    double G[9];
    for (int i = 0; i < 3; i++) {
        G[3 * i] = -c[0] * Rtr[i] - Q[3 * i] + Rtrr[3 * i];
        G[3 * i + 1] = Ra[i];
        G[3 * i + 2] = -c[2] * Rtr[i] - Q[3 * i + 2] + Rtrr[3 * i + 2];
    }
    const double trG = G[0] + G[4] + G[8], trQ = Q[0] + Q[4] + Q[8];
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) JS(3 + i, 3 + j) += G[3 * i + j] + Q[3 * i + j];
        JS(3 + i, 3 + i) -= trG + trQ;
    }
    /* normal -sum kn s s^T and springs' sum kg s s^T, s = (rho_z, 0, -rho_x) */
    const double D[9] = {Q[8] - N[8], 0.0, N[6] - Q[6], 0.0, 0.0, 0.0, N[2] - Q[2], 0.0,
                         Q[0] - N[0]};
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) JS(3 + i, 3 + j) += D[3 * i + j];
    /* force loads: [e_k]x [R g_k]x */
    for (int k = 0; k < 3; k++) {
        double Rg[3];
        pb_mv(R, m->ld + 3 + 3 * k, Rg);
        for (int i = 0; i < 3; i++) {
            JS(3 + i, 3 + k) += Rg[i];
            JS(3 + i, 3 + i) -= Rg[k];
        }
    }
    /* couples: d(I a) = (-[I a]x + I [a]x) dphi, d(a^T I a) = 2 (I a x a) . dphi */
    for (long e = 0; e < s->E; e++) {
        const double *ax = s->axes + 3 * e;
        double bv[3], h[3], Ia[3], IR[9], Iw[9], ds[3];
        for (int i = 0; i < 3; i++) bv[i] = R[i] * ax[0] + R[3 + i] * ax[1] + R[6 + i] * ax[2];
        pb_mv(s->I0, bv, h);
        const double sa = bv[0] * h[0] + bv[1] * h[1] + bv[2] * h[2], ts = m->ld[12 + e] / sa;
        pb_mv(R, h, Ia);
        pb_rmr(R, s->I0, IR, Iw);
        pb_cross(Ia, ax, ds);
        for (int j = 0; j < 3; j++) {
            double ej[3] = {0.0, 0.0, 0.0}, axe[3], col[3], ic[3];
            ej[j] = 1.0;
            pb_cross(ax, ej, axe);
            pb_mv(Iw, axe, col);
            pb_cross(ej, Ia, ic); /* -[I a]x e_j = e_j x I a */
            for (int i = 0; i < 3; i++)
                JS(3 + i, 3 + j) += ts * (col[i] + ic[i]) - (ts / sa) * Ia[i] * 2.0 * ds[j];
        }
    }
#undef JS
    if (!p->band) return;
    /* the gate's slope: per band site, a b^T with a = (-kt dg P d, rho x that), b = d delta */
    memcpy(Jg, Js, 36 * sizeof(double));
    for (long u = 0; u < s->U; u++) {
        const double *r = s->r + 3 * u;
        const double delta = pb_delta(r, R, c);
        double fn, kn, g, dg, rho[3], am[3];
        pb_site(s, m, u, delta, &fn, &kn, &g, &dg);
        if (dg == 0.0) continue;
        pb_mv(R, r, rho);
        const double kd = m->kt[u] * dg;
        const double a[3] = {-kd * (c[0] + rho[0] - r[0]), 0.0, -kd * (c[2] + rho[2] - r[2])};
        const double b[6] = {0.0, -1.0, 0.0, rho[2], 0.0, -rho[0]};
        pb_cross(rho, a, am);
        for (int k = 0; k < 6; k++)
            for (int i = 0; i < 3; i++) {
                Jg[6 * i + k] += a[i] * b[k];
                Jg[6 * (3 + i) + k] += am[i] * b[k];
            }
    }
}

/* Rodrigues, as batched._exp_t: R = I + a [phi]x + b [phi]x^2. */
static void pb_exp(const double *phi, double *E) {
    const double th2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2], th = sqrt(th2);
    double a, b;
    if (th < 1e-6) {
        a = 1.0 - th2 / 6.0;
        b = 0.5 - th2 / 24.0;
    } else {
        a = sin(th) / th;
        b = (1.0 - cos(th)) / (th * th);
    }
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) E[3 * i + j] = b * phi[i] * phi[j];
    const double d = 1.0 - b * th2;
    E[0] += d;
    E[4] += d;
    E[8] += d;
    E[1] -= a * phi[2];
    E[3] += a * phi[2];
    E[2] += a * phi[1];
    E[6] -= a * phi[1];
    E[5] -= a * phi[0];
    E[7] += a * phi[0];
}

/* (c, R) moved by alpha * step (translation, left rotation). */
static void pb_move(const double *c, const double *R, const double *step, double alpha,
                    double *c1, double *R1) {
    double phi[3], E[9];
    for (int i = 0; i < 3; i++) {
        c1[i] = c[i] + alpha * step[i];
        phi[i] = alpha * step[3 + i];
    }
    pb_exp(phi, E);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            R1[3 * i + j] = E[3 * i] * R[j] + E[3 * i + 1] * R[3 + j] + E[3 * i + 2] * R[6 + j];
}

/* Solve J x = -res (6); 0 when singular or not finite. */
static int pb_step(const double *J, const double *res, double *x) {
    double A[36];
    long piv[6];
    memcpy(A, J, sizeof A);
    for (int i = 0; i < 6; i++) x[i] = -res[i];
    if (lu_solve(A, x, 6, piv)) return 0;
    for (int i = 0; i < 6; i++)
        if (!isfinite(x[i])) return 0;
    return 1;
}

/* Backtracking from p along step: halvings 1..PB_HALVINGS, the first whose residual falls
 * below p's is taken into p (t: scratch). 1 if found. */
static int pb_search(const PlateShared *s, const PlateMember *m, PlatePoint *p, PlatePoint *t,
                     const double *step) {
    for (int k = 1; k <= PB_HALVINGS; k++) {
        pb_move(p->c, p->R, step, ldexp(1.0, -k), t->c, t->R);
        pb_eval(s, m, t);
        if (t->nrm < p->nrm) {
            pb_take(p, t);
            return 1;
        }
    }
    return 0;
}

/* One member from (c, R), as batched._solve_chunk: status 1 converged (fn, delta written),
 * 2 stalled (no step lowers the residual, or the plate turned past the tilt limit), 0 out
 * of iterations. */
static int pb_member(const PlateShared *s, PlateMember *m, double *c, double *R,
                     long max_iter, long long *iterations, double *fn, double *delta) {
    double Js[36], Jg[36], step[6], gstep[6], buf[4 * s->U];
    const double scale = m->ld[12 + s->E];
    PlatePoint p, t;
    p.fn = buf;
    p.delta = buf + s->U;
    t.fn = buf + 2 * s->U;
    t.delta = buf + 3 * s->U;
    pb_springs(s, m);
    memcpy(p.c, c, sizeof p.c);
    memcpy(p.R, R, sizeof p.R);
    pb_eval(s, m, &p);
    int status = 0;
    for (long it = 0;; it++) {
        if (p.nrm <= s->tol * scale) {
            memcpy(fn, p.fn, s->U * sizeof(double));
            memcpy(delta, p.delta, s->U * sizeof(double));
            status = 1;
            break;
        }
        if (it == max_iter) break;
        pb_jac(s, m, &p, Js, Jg);
        int finite = pb_step(Js, p.res, step), gate = 0;
        if (!finite) memset(step, 0, sizeof step);
        const double *newton = step;
        /* with a site in the lift-off band, Newton's own step (the gate's slope included);
         * the structured step stays the fall-back */
        if (p.band && pb_step(Jg, p.res, gstep)) {
            newton = gstep;
            gate = finite = 1;
        }
        pb_move(p.c, p.R, newton, 1.0, t.c, t.R);
        pb_eval(s, m, &t);
        int better = t.nrm < p.nrm;
        ++*iterations;
        if (better)
            pb_take(&p, &t);
        else if (finite) {
            better = pb_search(s, m, &p, &t, newton);
            if (!better && gate) better = pb_search(s, m, &p, &t, step);
        }
        /* past the tilt limit the plate has tipped off its points */
        if (!better || 0.5 * (p.R[0] + p.R[4] + p.R[8] - 1.0) <= s->cos_tilt) {
            status = 2;
            break;
        }
    }
    memcpy(c, p.c, sizeof p.c);
    memcpy(R, p.R, sizeof p.R);
    return status;
}

static PyObject *py_plate_batch(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *o[12];
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6],
                          &o[7], &o[8], &o[9], &o[10], &o[11]))
        return NULL;
    Buf bf[12];
    memset(bf, 0, sizeof bf);
    PyObject *ret = NULL;
    if (take(o[0], &bf[0], 0, 6 * 8, "plate ints") < 0) goto done;
    const long long *ints = bf[0].b.buf;
    const long U = (long)ints[0], J = (long)ints[1], E = (long)ints[2];
    const long max_iter = (long)ints[3], B = (long)ints[4], n_act = (long)ints[5];
    const long nc = U * J, nl = 13 + E;
    const Py_ssize_t d = 8;
    if (U < 1 || U > PB_MAX_SITES || J < 1 || E < 0 || B < 0 || n_act < 0 || n_act > B) {
        PyErr_Format(PyExc_ValueError, "kernel: plate sizes U %ld, J %ld, E %ld, B %ld, %ld active",
                     U, J, E, B, n_act);
        goto done;
    }
    if (take(o[1], &bf[1], 0, (4 + 3 * U + 9 + 3 * E) * d, "plate shared") < 0 ||
        take(o[2], &bf[2], 0, B * nc * d, "plate x") < 0 ||
        take(o[3], &bf[3], 0, B * nc * d, "plate dk") < 0 ||
        take(o[4], &bf[4], 0, B * U * d, "plate kt") < 0 ||
        take(o[5], &bf[5], 0, B * nl * d, "plate loads") < 0 ||
        take(o[6], &bf[6], 0, n_act * 8, "plate active") < 0 ||
        take(o[7], &bf[7], 1, B * 3 * d, "plate c") < 0 ||
        take(o[8], &bf[8], 1, B * 9 * d, "plate R") < 0 ||
        take(o[9], &bf[9], 1, B * U * d, "plate fn") < 0 ||
        take(o[10], &bf[10], 1, B * U * d, "plate delta") < 0 ||
        take(o[11], &bf[11], 1, B * 2 * 8, "plate iterations/status") < 0)
        goto done;
    const long long *act = bf[6].b.buf;
    for (long i = 0; i < n_act; i++)
        if (act[i] < 0 || act[i] >= B) {
            PyErr_Format(PyExc_ValueError, "kernel: plate member %lld out of range", act[i]);
            goto done;
        }
    const double *sh = bf[1].b.buf;
    double *rr = malloc((size_t)(6 * U + 1) * sizeof(double));
    if (!rr) {
        PyErr_NoMemory();
        goto done;
    }
    for (long u = 0; u < U; u++) {
        const double *r = sh + 4 + 3 * u;
        double *q = rr + 6 * u;
        q[0] = r[0] * r[0];
        q[1] = r[1] * r[0];
        q[2] = r[1] * r[1];
        q[3] = r[2] * r[0];
        q[4] = r[2] * r[1];
        q[5] = r[2] * r[2];
    }
    PlateShared s = {U, J, E, sh[0], sh[1], sh[2], sh[3], sh + 4, sh + 4 + 3 * U,
                     sh + 13 + 3 * U, rr};
    const double *x = bf[2].b.buf, *dk = bf[3].b.buf, *kt = bf[4].b.buf, *ld = bf[5].b.buf;
    double *c = bf[7].b.buf, *R = bf[8].b.buf, *fn = bf[9].b.buf, *delta = bf[10].b.buf;
    long long *st = bf[11].b.buf; /* iterations[B], then status[B] */
    Py_BEGIN_ALLOW_THREADS;
    for (long i = 0; i < n_act; i++) {
        const long b = (long)act[i];
        PlateMember m = {x + b * nc, dk + b * nc, kt + b * U, ld + b * nl, 0.0,
                         {0.0}, {0.0}};
        st[B + b] = pb_member(&s, &m, c + 3 * b, R + 9 * b, max_iter, st + b, fn + U * b,
                              delta + U * b);
    }
    Py_END_ALLOW_THREADS;
    free(rr);
    Py_INCREF(Py_None);
    ret = Py_None;
done:
    for (int k = 0; k < 12; k++)
        if (bf[k].held) PyBuffer_Release(&bf[k].b);
    return ret;
}

/* ---- uncertainty ---- */

/* The site outputs of one evaluation's per-site fields, as Propagator._site_rows:
 * normal force, compression, friction margin mu fn - |f_trial| (0 where mu is infinite),
 * tangential displacement (U kd, site-major). */
static void unc_site_rows(const Net *z, const double *site, double *y) {
    const long U = z->U, kd = z->d - 1;
    const double *delta = site, *fn = site + U, *trial = site + (2 + kd) * U;
    const double *ut = site + (2 + 2 * kd) * U;
    for (long u = 0; u < U; u++) {
        double tr = 0.0;
        for (long k = 0; k < kd; k++) tr += trial[u * kd + k] * trial[u * kd + k];
        tr = kd == 1 ? fabs(trial[u]) : sqrt(tr);
        y[u] = fn[u];
        y[U + u] = delta[u];
        y[2 * U + u] = isfinite(z->mu[u]) ? z->mu[u] * fn[u] - tr : 0.0;
        for (long k = 0; k < kd; k++) y[3 * U + u * kd + k] = ut[u * kd + k];
    }
}

/* Propagator._kink_ratios on the refresh's buffers (see its docstring for the method):
 * per site the largest ratio, over the published rows (poses, other sites' normal
 * forces) and the breakpoints of its curves within ks sd of its compression or
 * tangential displacement, of the std across the breakpoint to the first-order std (1:
 * none near). G (R6 + ns, n) per sigma; LU/piv the KKT factorisation; jac, Jp as
 * unc_sensitivities writes them; site0 the nominal per-site fields. */
static int unc_kink_ratios(const Net *z, const double *G, long n, long R6, const double *LU,
                           const long *piv, const double *jac, const double *Jp,
                           const double *site0, double ks, double *ratio) {
    const long U = z->U, d = z->d, kd = d - 1, N = z->N, D = z->D, ns = 3 * U + U * kd;
    const double *delta = site0, *fn = site0 + U, *ut = site0 + (2 + 2 * kd) * U;
    const double *comp = G + (R6 + U) * n;
    long cmax = 0;
    for (long u = 0; u < U; u++)
        cmax += (z->nx_off[u + 1] - z->nx_off[u]) + 2 * kd * (z->tx_off[u + 1] - z->tx_off[u]);
    for (long u = 0; u < U; u++) ratio[u] = 1.0;
    if (cmax == 0) return 0;
    const long R = R6 + U; /* published rows: poses, then normal forces */
    /* per candidate: site, the G row of its coordinate and the sign towards the
     * breakpoint, distance, slope step, direction (d) */
    long *cs = (long *)malloc(sizeof(long) * 2 * (size_t)cmax);
    double *cd = (double *)malloc(sizeof(double) * (size_t)cmax * (3 + d));
    double *col = (double *)malloc(sizeof(double) * (size_t)(D + R + n));
    if (!cs || !cd || !col) {
        free(cs);
        free(cd);
        free(col);
        return -1;
    }
    long nc = 0;
    for (long u = 0; u < U; u++) {
        if (fn[u] <= 0.0) continue;
        /* the normal curve's breakpoints past the onset, on the compression */
        double sd = 0.0;
        for (long j = 0; j < n; j++) sd += comp[u * n + j] * comp[u * n + j];
        double lim = ks * sqrt(sd), x = delta[u];
        for (long k = z->nx_off[u] + 1; k < z->nx_off[u + 1] && lim > 0.0; k++) {
            double b = z->nx[k], dk = z->ndk[k];
            if (!(b < 1e8 && dk != 0.0) || b < x - lim || b > x + lim) continue;
            double dist = b - x;
            cs[2 * nc] = u;
            cs[2 * nc + 1] = dist > 0.0 ? (R6 + U + u) + 1 : -((R6 + U + u) + 1);
            cd[nc * (3 + d)] = fabs(dist);
            cd[nc * (3 + d) + 1] = b > x ? dk : -dk;
            for (long a = 0; a < d; a++) cd[nc * (3 + d) + 3 + a] = -z->normal[u * d + a];
            nc++;
        }
        /* the odd tangential curve's, on |displacement|, and across zero */
        for (long t = 0; t < kd; t++) {
            long row = R6 + 3 * U + u * kd + t;
            double st = 0.0;
            for (long j = 0; j < n; j++) st += G[row * n + j] * G[row * n + j];
            double lt = ks * sqrt(st), xt = ut[u * kd + t], ax = fabs(xt);
            double sg = xt >= 0.0 ? 1.0 : -1.0;
            for (long k = z->tx_off[u]; k < z->tx_off[u + 1] && lt > 0.0; k++) {
                double b = z->tx[k], dk = z->tdk[k];
                if (!(b < 1e8 && dk != 0.0)) continue;
                for (int side = 0; side < 2; side++) {
                    double pos, step;
                    if (side == 0) {
                        if (b < ax - lt || b > ax + lt) continue;
                        pos = sg * b;
                        step = b > ax ? dk : -dk;
                    } else {
                        if (b > lt - ax) continue;
                        pos = -sg * b;
                        step = dk;
                    }
                    double dist = pos - xt;
                    cs[2 * nc] = u;
                    cs[2 * nc + 1] = dist > 0.0 ? row + 1 : -(row + 1);
                    cd[nc * (3 + d)] = fabs(dist);
                    cd[nc * (3 + d) + 1] = step;
                    for (long a = 0; a < d; a++)
                        cd[nc * (3 + d) + 3 + a] = z->tangent[(u * kd + t) * d + a];
                    nc++;
                }
            }
        }
    }
    double *v = col, *w = col + D, *ac = w + R;
    for (long c = 0; c < nc; c++) {
        const long u = cs[2 * c], node = (long)z->site_node[u] * d;
        const long arow = labs(cs[2 * c + 1]) - 1;
        const double sgn = cs[2 * c + 1] > 0 ? 1.0 : -1.0, dist = cd[c * (3 + d)];
        const double step = cd[c * (3 + d) + 1], *e = cd + c * (3 + d) + 3;
        for (long k = 0; k < D; k++) v[k] = 0.0;
        for (long a = 0; a < d; a++) v[node + a] = e[a];
        lu_apply(LU, D, piv, v);
        double ev = 0.0;
        for (long a = 0; a < d; a++) ev += e[a] * v[node + a];
        const double fac = sgn * step / (1.0 - step * ev);
        for (long r = 0; r < R6; r++) {
            double s = 0.0;
            for (long k = 0; k < N; k++) s += Jp[r * N + k] * v[k];
            w[r] = s * fac;
        }
        for (long r = 0; r < U; r++) {
            double s = 0.0;
            for (long a = 0; a < d; a++) s += jac[a * ns + r] * v[(long)z->site_node[r] * d + a];
            w[R6 + r] = r == u ? 0.0 : s * fac; /* the site's own force: the step acts on it */
        }
        double s2 = 0.0;
        for (long j = 0; j < n; j++) {
            ac[j] = sgn * G[arow * n + j];
            s2 += ac[j] * ac[j];
        }
        const double s = sqrt(s2), tt = dist / s;
        const double pdf = exp(-0.5 * tt * tt) * 0.3989422804014327, /* 1/sqrt(2 pi) */ sf = 0.5 * erfc(tt / sqrt(2.0));
        const double e1 = s * pdf - dist * sf, e2 = (s2 + dist * dist) * sf - dist * s * pdf;
        const double eu = s2 * sf;
        for (long r = 0; r < R; r++) {
            const double *g = G + r * n; /* rows 0..R6 poses, then R6.. normal forces */
            double g2 = 0.0, ga = 0.0;
            for (long j = 0; j < n; j++) {
                g2 += g[j] * g[j];
                ga += g[j] * ac[j];
            }
            if (!(g2 > 0.0)) continue;
            const double beta = ga / s2, wr = w[r];
            const double var = g2 + 2.0 * eu * beta * wr + (e2 - e1 * e1) * wr * wr;
            const double q = sqrt(fmax(var, 0.0) / g2);
            if (q > ratio[u]) ratio[u] = q;
        }
    }
    free(cs);
    free(cd);
    free(col);
    return 0;
}

/* Doubles unc_sensitivities writes for n sources and R = 6A + 3U + U kd output rows:
 * A (D D), dq (N n), G (R n), jac (d (3U + U kd)), J_pose (6A N), the nominal
 * evaluation's F (N), per-site fields ((2 + 3 kd) U) and segment tensions (S), and the
 * breakpoint check's ratio per site (U). */
static Py_ssize_t unc_out_len(const Net *z, long A, long n) {
    const long kd = z->d - 1, ns = 3 * z->U + z->U * kd;
    return z->D * z->D + z->N * n + (6 * A + ns) * n + z->d * ns + 6 * A * z->N +
           z->N + (2 + 3 * kd) * z->U + z->S + z->U;
}

/* unc_sensitivities(ints, stat, inp, q, lam, stats, inps, steps, sigma, aints, astat,
 *                   bone, colour, qstep, kink_sigmas, out) -> status (0, or 1: singular)
 * One refresh of Propagator.sensitivities (2D) at a solved (q, lam) with no re-solve:
 * the nominal evaluation (inp: the solve's input buffer with the updated history) and its
 * KKT matrix A; per source j one evaluation of its model (stats[j], inps[j]: the layout
 * and input buffer at z = steps[j], same ints) for the columns of dr/dz and of the site
 * outputs' dy/dz|q; dq/dz = -A^-1 dr/dz (one factorisation); the site outputs' d/dq from
 * d evaluations moving every site node along one axis by qstep; the attachment poses'
 * Jacobian J_pose (finish_core's poses) by moving the nodes of one colour (int64 per
 * node, -1: none; no attachment has two nodes of one colour) along one axis at a time. G = dy/dz sigma (per
 * sigma[j] of each source): translation (3A: x, y, 0), rotation (3A: 0, 0, angle), then
 * the site outputs (unc_site_rows); then the breakpoint check (unc_kink_ratios, within
 * kink_sigmas sd); layout of out: unc_out_len. */
static PyObject *py_unc_sensitivities(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *o[3], *oq, *olam, *ostats, *oinps, *osteps, *osig, *oai, *oas, *obone, *ocol,
        *oout;
    double qstep, ks;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOOddO", &o[0], &o[1], &o[2], &oq, &olam, &ostats,
                          &oinps, &osteps, &osig, &oai, &oas, &obone, &ocol, &qstep, &ks, &oout))
        return NULL;
    Buf bf[3], bq = {0}, bl = {0}, bs = {0}, bsg = {0}, ba = {0}, bas = {0}, bb = {0}, bc = {0},
        bo = {0};
    memset(bf, 0, sizeof(bf));
    PyObject *ret = NULL, *fs = NULL, *fi = NULL;
    double *mem = NULL;
    long *piv = NULL;
    Net z;
    long nbones, nref;
    if (load_net(o, bf, &z) < 0) goto done;
    if (z.d != 2) {
        PyErr_SetString(PyExc_ValueError, "kernel: sensitivities cover 2D networks");
        goto done;
    }
    const long N = z.N, D = z.D, U = z.U, d = z.d, kd = d - 1, ns = 3 * U + U * kd;
    const long nsite = (2 + 3 * kd) * U;
    fs = PySequence_Fast(ostats, "kernel: stats must be a sequence");
    fi = fs ? PySequence_Fast(oinps, "kernel: inps must be a sequence") : NULL;
    if (!fi) goto done;
    const long n = (long)PySequence_Fast_GET_SIZE(fs);
    if (PySequence_Fast_GET_SIZE(fi) != n) {
        PyErr_SetString(PyExc_ValueError, "kernel: stats and inps differ in length");
        goto done;
    }
    if (take(oq, &bq, 0, 8 * N, "q") < 0) goto done;
    if (take(olam, &bl, 0, 8 * z.m, "lam") < 0) goto done;
    if (take(osteps, &bs, 0, 8 * n, "steps") < 0) goto done;
    if (take(osig, &bsg, 0, 8 * n, "sigma") < 0) goto done;
    if (take(oai, &ba, 0, 8 * 2, "aints") < 0) goto done;
    if (check_attachments(&z, &ba, &nbones, &nref) < 0) goto done;
    if (take(oas, &bas, 0, 8 * (U + nref), "astat") < 0) goto done;
    if (take(obone, &bb, 0, 8 * 6 * nbones, "bone") < 0) goto done;
    if (take(ocol, &bc, 0, 8 * z.n, "colour") < 0) goto done;
    const long long *ai = (const long long *)ba.b.buf, *colour = (const long long *)bc.b.buf;
    const long A = (long)ai[0], R6 = 6 * A, nfin = finish_len(&z, ai);
    if (take(oout, &bo, 1, 8 * unc_out_len(&z, A, n), "out") < 0) goto done;
    const double *q = (const double *)bq.b.buf, *lam = (const double *)bl.b.buf;
    const double *steps = (const double *)bs.b.buf, *bone = (const double *)bb.b.buf;
    const double *as = (const double *)bas.b.buf;
    double *KKT = (double *)bo.b.buf, *dq = KKT + D * D, *Y = dq + N * n, *jac = Y + (R6 + ns) * n;
    double *Jp = jac + d * ns, *F0 = Jp + R6 * N, *site0 = F0 + N, *tension0 = site0 + nsite;
    double *kink = tension0 + z.S;
    const double *sigma = (const double *)bsg.b.buf;
    /* work: F, K, C, site, tension, r, A (residual's), LU, s0, rows, column, qc, two
     * finish outputs */
    const size_t nw = (size_t)(2 * N + 2 * N * N + nsite + z.S + D + 2 * D * D + 2 * ns + D + N +
                               2 * nfin);
    mem = (double *)malloc(sizeof(double) * nw);
    piv = (long *)malloc(sizeof(long) * (size_t)(D > 0 ? D : 1));
    if (!mem || !piv) {
        PyErr_NoMemory();
        goto done;
    }
    double *F = mem, *K = F + N, *C = K + N * N, *site = C + N * N, *tension = site + nsite;
    double *r = tension + z.S, *Aw = r + D, *LU = Aw + D * D, *s0 = LU + D * D, *rows = s0 + ns;
    double *col = rows + ns, *qc = col + D, *fin0 = qc + N, *fin1 = fin0 + nfin;
    Work wk = {F, K, C, site, tension, NULL, r, Aw};
    residual(&z, q, lam, &wk, 1);
    memcpy(KKT, Aw, sizeof(double) * D * D);
    memcpy(LU, Aw, sizeof(double) * D * D);
    memcpy(site0, site, sizeof(double) * nsite);
    memcpy(tension0, tension, sizeof(double) * z.S);
    unc_site_rows(&z, site, s0);
    memcpy(F0, F, sizeof(double) * N);
    if (lu_factor(LU, D, piv)) {
        ret = PyLong_FromLong(1);
        goto done;
    }
    for (long j = 0; j < n; j++) {
        PyObject *oj[3] = {o[0], PySequence_Fast_GET_ITEM(fs, j), PySequence_Fast_GET_ITEM(fi, j)};
        Buf bj[3];
        memset(bj, 0, sizeof(bj));
        Net zj;
        int bad = load_net(oj, bj, &zj) < 0;
        if (!bad && (zj.N != N || zj.U != U || zj.m != z.m)) {
            PyErr_SetString(PyExc_ValueError, "kernel: a source's layout differs in size");
            bad = 1;
        }
        if (!bad) {
            evaluate(&zj, q, NULL, F, K, NULL, site, tension);
            unc_site_rows(&zj, site, rows);
        }
        for (int k = 0; k < 3; k++)
            if (bj[k].held) PyBuffer_Release(&bj[k].b);
        if (bad) goto done;
        const double h = steps[j];
        for (long k = 0; k < N; k++) col[k] = -(F[k] - F0[k]) / h;
        for (long k = N; k < D; k++) col[k] = 0.0;
        lu_apply(LU, D, piv, col);
        for (long k = 0; k < N; k++) dq[k * n + j] = col[k];
        for (long k = 0; k < ns; k++) Y[(R6 + k) * n + j] = (rows[k] - s0[k]) / h;
    }
    /* the site outputs along each axis of their own site node */
    for (long c = 0; c < d; c++) {
        memcpy(qc, q, sizeof(double) * N);
        for (long u = 0; u < U; u++) qc[z.site_node[u] * d + c] = q[z.site_node[u] * d + c] + qstep;
        evaluate(&z, qc, NULL, F, K, NULL, site, tension);
        unc_site_rows(&z, site, rows);
        for (long k = 0; k < ns; k++) {
            double g = (rows[k] - s0[k]) / qstep;
            long u = k < 3 * U ? k % U : (k - 3 * U) / kd;
            const double *dqr = dq + (z.site_node[u] * d + c) * n;
            jac[c * ns + k] = g;
            for (long j = 0; j < n; j++) Y[(R6 + k) * n + j] += g * dqr[j];
        }
    }
    /* the attachment poses (finish_core's) moving the attachment nodes of one colour
     * along one axis at a time: no attachment has two nodes of one colour */
    memset(Jp, 0, sizeof(double) * R6 * N);
    finish_core(&z, site0, q, ai, as, bone, fin0);
    long ncol = 0;
    for (long i = 0; i < z.n; i++)
        if (colour[i] + 1 > ncol) ncol = (long)colour[i] + 1;
    for (long col = 0; col < ncol; col++)
        for (long c = 0; c < d; c++) {
            memcpy(qc, q, sizeof(double) * N);
            for (long i = 0; i < z.n; i++)
                if (colour[i] == col) qc[d * i + c] = q[d * i + c] + qstep;
            finish_core(&z, site0, qc, ai, as, bone, fin1);
            const double *t0 = fin0 + 4 * U, *t1 = fin1 + 4 * U;
            long pos = 2;
            for (long a = 0; a < A; a++) {
                const long k = (long)ai[pos + 1];
                const long long *ids = ai + pos + 2;
                for (long i = 0; i < k; i++) {
                    if (colour[ids[i]] != col) continue;
                    const long dof = d * (long)ids[i] + c;
                    Jp[(3 * a) * N + dof] = (t1[2 * a] - t0[2 * a]) / qstep;
                    Jp[(3 * a + 1) * N + dof] = (t1[2 * a + 1] - t0[2 * a + 1]) / qstep;
                    Jp[(3 * (A + a) + 2) * N + dof] = (t1[2 * A + a] - t0[2 * A + a]) / qstep;
                    break;
                }
                pos += 2 + k;
            }
        }
    for (long rr = 0; rr < R6; rr++)
        for (long j = 0; j < n; j++) {
            double s = 0.0;
            for (long k = 0; k < N; k++) s += Jp[rr * N + k] * dq[k * n + j];
            Y[rr * n + j] = s;
        }
    for (long k = 0; k < (R6 + ns) * n; k++) Y[k] *= sigma[k % n];
    if (unc_kink_ratios(&z, Y, n, R6, LU, piv, jac, Jp, site0, ks, kink) < 0) {
        PyErr_NoMemory();
        goto done;
    }
    ret = PyLong_FromLong(0);
done:
    for (int k = 0; k < 3; k++)
        if (bf[k].held) PyBuffer_Release(&bf[k].b);
    Buf *held[] = {&bq, &bl, &bs, &bsg, &ba, &bas, &bb, &bc, &bo};
    for (int k = 0; k < 9; k++)
        if (held[k]->held) PyBuffer_Release(&held[k]->b);
    Py_XDECREF(fs);
    Py_XDECREF(fi);
    free(mem);
    free(piv);
    return ret;
}

/* unc_check(delta, fn, trial, ut, pressure, state, ref_state, box, thr, gap, flags, kd,
 *           check) -> (stale, top, ties)
 * Propagator.update's per-input work besides a refresh (U sites, kd tangents each):
 * stale (with check) when a contact state differs from ref_state (int64) or a site
 * coordinate (delta, then ut site-major) lies outside box (lo: U + U kd, then hi); else
 * the per-site FirstOrder flags into flags (int64 U), as Propagator._flags: contact
 * transition where |delta| < thr[0..U), slip transition where fn > 0 and
 * |mu fn - |trial|| < thr[U..2U) (mu: thr[2U..3U)), else thr[3U..4U) (the refresh's
 * curve-kink flag); the peak's site (the first highest pressure) and how many other
 * sites are within gap[top, i] of it. */
static PyObject *py_unc_check(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *o[11];
    long kd;
    int check;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOlp", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5],
                          &o[6], &o[7], &o[8], &o[9], &o[10], &kd, &check))
        return NULL;
    Buf bf[11];
    memset(bf, 0, sizeof(bf));
    PyObject *ret = NULL;
    if (take(o[0], &bf[0], 0, 0, "delta") < 0) goto done;
    const long U = (long)(bf[0].b.len / 8), nc = U + U * kd;
    const Py_ssize_t need[11] = {8 * U, 8 * U,      8 * U * kd, 8 * U * kd, 8 * U,     8 * U,
                                 8 * U, 8 * 2 * nc, 8 * 4 * U,  8 * U * U,  8 * U};
    const char *what[11] = {"delta", "fn",  "trial", "ut",  "pressure", "state",
                            "ref_state", "box", "thr", "gap", "flags"};
    for (int k = 1; k < 11; k++)
        if (take(o[k], &bf[k], k == 10, need[k], what[k]) < 0) goto done;
    const double *delta = (const double *)bf[0].b.buf, *fn = (const double *)bf[1].b.buf;
    const double *trial = (const double *)bf[2].b.buf, *ut = (const double *)bf[3].b.buf;
    const double *p = (const double *)bf[4].b.buf, *box = (const double *)bf[7].b.buf;
    const double *thr = (const double *)bf[8].b.buf, *gap = (const double *)bf[9].b.buf;
    const long long *st = (const long long *)bf[5].b.buf, *ref = (const long long *)bf[6].b.buf;
    long long *flags = (long long *)bf[10].b.buf;
    if (check) {
        int stale = 0;
        for (long u = 0; u < U && !stale; u++) stale = st[u] != ref[u];
        for (long k = 0; k < nc && !stale; k++) {
            double v = k < U ? delta[k] : ut[k - U];
            stale = v < box[k] || v > box[nc + k];
        }
        if (stale) {
            ret = Py_BuildValue("iii", 1, 0, 0);
            goto done;
        }
    }
    long top = 0, ties = 0;
    for (long u = 0; u < U; u++) {
        double tr = 0.0;
        for (long k = 0; k < kd; k++) tr += trial[u * kd + k] * trial[u * kd + k];
        tr = kd == 1 ? fabs(trial[u]) : sqrt(tr);
        if (fabs(delta[u]) < thr[u])
            flags[u] = 1; /* FirstOrder.CONTACT_TRANSITION */
        else if (fn[u] > 0.0 && fabs(thr[2 * U + u] * fn[u] - tr) < thr[U + u])
            flags[u] = 2; /* SLIP_TRANSITION */
        else
            flags[u] = (long long)thr[3 * U + u];
        if (p[u] > p[top]) top = u;
    }
    for (long u = 0; u < U; u++)
        if (u != top && p[top] - p[u] < gap[top * U + u]) ties++;
    ret = Py_BuildValue("ili", 0, top, ties);
done:
    for (int k = 0; k < 11; k++)
        if (bf[k].held) PyBuffer_Release(&bf[k].b);
    return ret;
}

static PyMethodDef methods[] = {
    {"newton", py_newton, METH_VARARGS,
     "newton(ints, stat, inp, q, lam, F, K, C, site, tension, tol, max_iter) -> "
     "(status, iterations, max force residual)"},
    {"forces", py_forces, METH_VARARGS,
     "forces(ints, stat, inp, q, v, clip, F, K, C, site, tension) -> None: forces and "
     "Jacobians at a state"},
    {"finish", py_finish, METH_VARARGS,
     "finish(ints, stat, inp, site, q, aints, astat, bone, out) -> None: history update and "
     "outputs after a converged solve"},
    {"sequence", py_sequence, METH_VARARGS,
     "sequence(ints, stat, aints, astat, inp, bone, warm_q, warm_lam, sub, tol, max_iter, Q, "
     "LAM, OUT, start, steps_i, steps_d, useq, times, group) -> (row, status): static 2D "
     "solves of a quasi-static sequence, slip sub-steps included"},
    {"plate_batch", py_plate_batch, METH_VARARGS,
     "plate_batch(ints, shared, x, dk, kt, loads, active, c, R, fn, delta, iterations_status) "
     "-> None: the design sweep's rigid-plate equilibria of the active members, one at a time"},
    {"unc_sensitivities", py_unc_sensitivities, METH_VARARGS,
     "unc_sensitivities(ints, stat, inp, q, lam, stats, inps, steps, sigma, aints, astat, "
     "bone, colour, qstep, kink_sigmas, out) -> status: one first-order uncertainty refresh "
     "(2D)"},
    {"warm_step", py_warm_step, METH_VARARGS,
     "warm_step(ints, stat, inp, aints, astat, bone, loads_i, loads_d, u, slip, relax, dt, "
     "q_last, lam_last, q_prev, lam_prev, s, tol, max_iter, buf) -> (status, iterations, "
     "max force residual): the live estimator's warm-started static solve, finish and "
     "estimate in one call"},
    {"unc_check", py_unc_check, METH_VARARGS,
     "unc_check(delta, fn, trial, ut, pressure, state, ref_state, box, thr, gap, flags, kd, "
     "check) -> (stale, top, ties): the per-input staleness check and flags"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "_kernel",
    .m_doc = "Compiled Newton kernel of the 2D PHRII network",
    .m_size = -1,
    .m_methods = methods,
};

/* bumped with every change of the array layout; kernel.py refuses a stale build */
#define LAYOUT_VERSION 9

PyMODINIT_FUNC PyInit__kernel(void) {
    PyObject *mod = PyModule_Create(&module);
    if (mod && PyModule_AddIntConstant(mod, "LAYOUT_VERSION", LAYOUT_VERSION) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
