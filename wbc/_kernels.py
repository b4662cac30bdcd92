"""Compiled (Numba) inner loops of the iLQG solver's per-knot work.

A linearized knot used to spend most of its time in about a hundred small NumPy calls
of a microsecond each. The kernels here do that work in a few calls per knot, on arrays
laid out once (per set of cost weights, by `wbc._costs._Plan`):

- `frame_terms`: residuals and Jacobians of the frame terms of a cost model (frame
  velocity, relative orientation, frame vertical, frame position), from what Pinocchio
  computed for each frame;
- `accumulate`: the activations (quadratic, barrier, smooth-abs) and their Gauss-Newton
  gradient and Hessian, using that a term's Jacobian rows are non-zero only on its span
  of columns and that an inactive barrier row contributes nothing;
- `free_flyer_step_jacobian`: the step Jacobian of the semi-implicit Euler step;
- `riccati_knot` / `value_update`: one knot of the backward pass.

Compiled on first use and cached on disk (``cache=True``): the first process on a
machine pays a few seconds, later ones load the cache.
"""

from __future__ import annotations

import numba
import numpy as np

QUADRATIC, BARRIER, SMOOTH_ABS = 0, 1, 2


@numba.njit(cache=True, nogil=True)
def accumulate(
    r_dense, J_dense, r_ident, w_dense, w_ident,
    kind, term, row0, row1, col0, col1, dense, weight, p,
    scale, diff, values, Lz, Lzz, g, H,
):  # pragma: no cover - compiled
    """Activations of the compiled terms; with ``diff`` their Gauss-Newton derivatives.

    For term ``k`` (``kind[k]``: quadratic, barrier or smooth-abs) the residual is
    ``r[row0[k]:row1[k]]`` of ``r_dense`` (Jacobian rows in ``J_dense``, non-zero on
    columns ``col0[k]:col1[k]``) when ``dense[k]``, else of ``r_ident`` (Jacobian: the
    identity on those columns). ``w_*`` are the activations' own per-row weights.
    Writes ``values[term[k]] = weight[k] * a(r)`` and returns their sum; with ``diff``
    adds ``scale * weight[k] * (J^T a', J^T a'' J)`` to ``Lz``, ``Lzz``. ``g`` (rows)
    and ``H`` (nz, nz) are scratch.
    """
    total = 0.0
    nz = Lz.shape[0]
    if diff:
        H[:, :] = 0.0
    for k in range(kind.shape[0]):
        a0, a1, c0, c1 = row0[k], row1[k], col0[k], col1[k]
        if dense[k]:
            r, aw = r_dense, w_dense
        else:
            r, aw = r_ident, w_ident
        n = a1 - a0
        c = 0.0
        s = 1.0
        if kind[k] == SMOOTH_ABS:
            s2 = 0.0
            for i in range(n):
                s2 += aw[a0 + i] * r[a0 + i] * r[a0 + i]
            s = np.sqrt(s2 + p[k] * p[k])
            value = s - p[k]
            for i in range(n):
                g[i] = aw[a0 + i] * r[a0 + i] / s
            c = 1.0 / s
        else:
            value = 0.0
            for i in range(n):
                ri = r[a0 + i]
                if kind[k] == BARRIER and not ri > 0.0:
                    g[i] = 0.0
                else:
                    g[i] = aw[a0 + i] * ri
                    value += g[i] * ri
            value *= 0.5
        v = weight[k] * value
        values[term[k]] = v
        total += v
        if not diff:
            continue
        w = scale * weight[k]
        if dense[k]:
            for i in range(n):
                gi = g[i]
                if kind[k] == SMOOTH_ABS:
                    hi = aw[a0 + i] / s
                elif kind[k] == BARRIER and not r[a0 + i] > 0.0:
                    continue
                else:
                    hi = aw[a0 + i]
                Ji = J_dense[a0 + i]
                wg, wh = w * gi, w * hi
                for a in range(c0, c1):
                    Lz[a] += wg * Ji[a]
                if wh == 0.0:
                    continue
                for a in range(c0, c1):
                    ja = wh * Ji[a]
                    if ja != 0.0:
                        Ha = H[a]
                        for b in range(a, c1):
                            Ha[b] += ja * Ji[b]
            if c != 0.0:
                # - c (J^T g)(J^T g)^T: the smooth-abs curvature along its gradient.
                jg = np.zeros(c1 - c0)
                for i in range(n):
                    Ji = J_dense[a0 + i]
                    for a in range(c0, c1):
                        jg[a - c0] += g[i] * Ji[a]
                wc = w * c
                for a in range(c1 - c0):
                    for b in range(a, c1 - c0):
                        H[c0 + a, c0 + b] -= wc * jg[a] * jg[b]
        else:
            for i in range(n):
                col = c0 + i
                Lz[col] += w * g[i]
                if kind[k] == SMOOTH_ABS:
                    H[col, col] += w * aw[a0 + i] / s
                elif kind[k] == QUADRATIC or r[a0 + i] > 0.0:
                    H[col, col] += w * aw[a0 + i]
            if c != 0.0:
                wc = w * c
                for a in range(n):
                    for b in range(a, n):
                        H[c0 + a, c0 + b] -= wc * g[a] * g[b]
    if diff:
        # H holds the upper triangle: add it and its mirror.
        for a in range(nz):
            Lzz[a, a] += H[a, a]
            for b in range(a + 1, nz):
                hab = H[a, b]
                if hab != 0.0:
                    Lzz[a, b] += hab
                    Lzz[b, a] += hab
    return total


# ------------------------------------------------------------------ frame terms

FRAME_VELOCITY, RELATIVE_ORIENTATION, FRAME_VERTICAL, FRAME_POSITION = 0, 1, 2, 3


@numba.njit(cache=True, nogil=True)
def log3(R, out):  # pragma: no cover - compiled
    """``out = log(R)`` (3,) of a rotation matrix; returns the angle."""
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    c = min(1.0, max(-1.0, c))
    ax, ay, az = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    # sin(theta) = |antisymmetric part| / 2: atan2 is accurate at 0 and pi, arccos is not.
    theta = np.arctan2(0.5 * np.sqrt(ax * ax + ay * ay + az * az), c)
    if theta < 1e-4:
        f = 0.5 + theta * theta / 12.0
        out[0], out[1], out[2] = f * ax, f * ay, f * az
    elif theta < np.pi - 1e-3:
        f = theta / (2.0 * np.sin(theta))
        out[0], out[1], out[2] = f * ax, f * ay, f * az
    else:
        # Near pi the antisymmetric part vanishes: the axis from the diagonal
        # (R_ii = c + (1 - c) a_i^2), its signs from what is left of the antisymmetric part.
        s = (ax, ay, az)
        for i in range(3):
            a = np.sqrt(max(0.0, (R[i, i] - c) / (1.0 - c)))
            out[i] = theta * (a if s[i] >= 0.0 else -a)
    return theta


@numba.njit(cache=True, nogil=True)
def jlog3(theta, w, out):  # pragma: no cover - compiled
    """``out`` (3, 3) = the Jacobian of log3 at a rotation of log ``w`` (angle ``theta``):
    ``alpha w w^T + beta I + 0.5 [w]x``."""
    if theta < 1e-4:
        t2 = theta * theta
        beta = 1.0 - t2 / 12.0
        alpha = 1.0 / 12.0 + t2 / 720.0
    else:
        beta = 0.5 * theta * np.sin(theta) / (1.0 - np.cos(theta))
        alpha = (1.0 - beta) / (theta * theta)
    for i in range(3):
        for j in range(3):
            out[i, j] = alpha * w[i] * w[j]
        out[i, i] += beta
    out[0, 1] -= 0.5 * w[2]
    out[0, 2] += 0.5 * w[1]
    out[1, 0] += 0.5 * w[2]
    out[1, 2] -= 0.5 * w[0]
    out[2, 0] -= 0.5 * w[1]
    out[2, 1] += 0.5 * w[0]


@numba.njit(cache=True, nogil=True)
def frame_terms(
    T, vl, DQ, DV, code, fa, fb, row, comp0, comp1, comps, refs, ref0, diff, r, J
):  # pragma: no cover - compiled
    """Residuals (and with ``diff`` Jacobians) of the frame terms of one knot.

    Per frame ``f``: world placement ``T[f]`` (4, 4), LOCAL spatial velocity
    ``vl[f]`` (linear, angular), its derivatives ``DQ[f]``, ``DV[f]`` in (dq, dv) (``DV``
    is the LOCAL frame Jacobian; for frames without velocity terms only ``DV`` is read).
    Term ``k`` of kind ``code[k]`` on frame ``fa[k]`` (and ``fb[k]``) writes its rows from
    ``row[k]`` of ``r`` and ``J``; its components (velocity) or axes (position) are
    ``comps[comp0[k]:comp1[k]]``, its reference ``refs[ref0[k]:]``.
    """
    nv = DV.shape[2]
    Rrel = np.empty((3, 3))
    w = np.empty(3)
    Jl = np.empty((3, 3))
    Jd = np.empty((3, nv))
    R = T[:, :3, :3]
    for k in range(code.shape[0]):
        f, r0 = fa[k], row[k]
        Rf = R[f]
        if code[k] == FRAME_VELOCITY:
            v = vl[f]
            for n in range(comp1[k] - comp0[k]):
                comp = comps[comp0[k] + n]
                b, i = 3 * (comp // 3), comp % 3
                r[r0 + n] = (
                    Rf[i, 0] * v[b] + Rf[i, 1] * v[b + 1] + Rf[i, 2] * v[b + 2]
                    - refs[ref0[k] + n]
                )
                if not diff:
                    continue
                # d nu_w = R d nu_l - R [nu_l]x d theta,  d theta = J_l,ang dq
                x, y, z = v[b], v[b + 1], v[b + 2]
                Jrow = J[r0 + n]
                A, B = DQ[f], DV[f]
                for col in range(nv):
                    wx, wy, wz = B[3, col], B[4, col], B[5, col]
                    s0 = A[b, col] - (-z * wy + y * wz)
                    s1 = A[b + 1, col] - (z * wx - x * wz)
                    s2 = A[b + 2, col] - (-y * wx + x * wy)
                    Jrow[col] = Rf[i, 0] * s0 + Rf[i, 1] * s1 + Rf[i, 2] * s2
                    Jrow[nv + col] = (
                        Rf[i, 0] * B[b, col] + Rf[i, 1] * B[b + 1, col] + Rf[i, 2] * B[b + 2, col]
                    )
        elif code[k] == RELATIVE_ORIENTATION:
            Ra = R[f]
            Rb = R[fb[k]]
            for i in range(3):
                for j in range(3):
                    Rrel[i, j] = Ra[0, i] * Rb[0, j] + Ra[1, i] * Rb[1, j] + Ra[2, i] * Rb[2, j]
            theta = log3(Rrel, w)
            r[r0], r[r0 + 1], r[r0 + 2] = w[0], w[1], w[2]
            if not diff:
                continue
            jlog3(theta, w, Jl)
            Ja, Jb = DV[f], DV[fb[k]]
            # J = Jlog3 (Jb - Rrel^T Ja), angular rows
            for i in range(3):
                for col in range(nv):
                    Jd[i, col] = Jb[3 + i, col] - (
                        Rrel[0, i] * Ja[3, col] + Rrel[1, i] * Ja[4, col] + Rrel[2, i] * Ja[5, col]
                    )
            for i in range(3):
                Jrow = J[r0 + i]
                for col in range(nv):
                    Jrow[col] = (
                        Jl[i, 0] * Jd[0, col] + Jl[i, 1] * Jd[1, col] + Jl[i, 2] * Jd[2, col]
                    )
        elif code[k] == FRAME_VERTICAL:
            r[r0], r[r0 + 1] = Rf[0, 2], Rf[1, 2]
            if not diff:
                continue
            # d(R e_z) = -R [e_z]x w: rows x, y
            Jw = DV[f]
            for i in range(2):
                Jrow = J[r0 + i]
                for col in range(nv):
                    Jrow[col] = Rf[i, 0] * Jw[4, col] - Rf[i, 1] * Jw[3, col]
        else:  # FRAME_POSITION
            for n in range(comp1[k] - comp0[k]):
                ax = comps[comp0[k] + n]
                r[r0 + n] = T[f, ax, 3] - refs[ref0[k] + n]
                if not diff:
                    continue
                Jrow = J[r0 + n]
                Jf = DV[f]
                for col in range(nv):
                    Jrow[col] = (
                        Rf[ax, 0] * Jf[0, col] + Rf[ax, 1] * Jf[1, col] + Rf[ax, 2] * Jf[2, col]
                    )


# ------------------------------------------------------------------ dynamics


@numba.njit(cache=True, nogil=True)
def free_flyer_step_jacobian(a_q, a_v, a_tau, dt, Jq, Jv, F):  # pragma: no cover - compiled
    """``F = [Fx Fu]`` (2 nv, 2 nv + nu) of the semi-implicit Euler step of a free-flyer
    robot: ``dv' = dv + dt (a_q dq + a_v dv + a_tau du)``, ``dq' = Jq dq + Jv dt dv'``,
    where ``Jq``, ``Jv`` (``dIntegrate``) are the identity outside their 6x6 base block.
    ``a_tau`` is (nv, nv): its first 6 columns (the unactuated base) are skipped."""
    nv = a_q.shape[0]
    nu = F.shape[1] - 2 * nv
    for i in range(nv):
        Fv = F[nv + i]
        for j in range(nv):
            Fv[j] = a_q[i, j] * dt
            Fv[nv + j] = a_v[i, j] * dt
        Fv[nv + i] += 1.0
        for j in range(nu):
            Fv[2 * nv + j] = a_tau[i, 6 + j] * dt
    for i in range(6, nv):
        Fq, Fv = F[i], F[nv + i]
        for c in range(2 * nv + nu):
            Fq[c] = Fv[c] * dt
        Fq[i] += 1.0
    for i in range(6):
        Fq = F[i]
        for c in range(2 * nv + nu):
            s = 0.0
            for m in range(6):
                s += Jv[i, m] * F[nv + m, c]
            Fq[c] = s * dt
        for m in range(6):
            Fq[m] += Jq[i, m]


# ------------------------------------------------------------------ Riccati recursion


@numba.njit(cache=True, nogil=True)
def riccati_knot(
    F, Lz, Lzz, Vx, Vxx, mu, ndx, u, lo, hi, bounded, Qz, Qzz, VF, L, k, K, QuuK, tmp
):  # pragma: no cover - compiled
    """One knot of the Riccati recursion (`wbc._solver._backward`).

    ``Qz = Lz + F^T Vx``, ``Qzz = Lzz + F^T Vxx F``; the Cholesky factor ``L`` of
    ``Q_uu + mu I``; ``k = -(Q_uu + mu I)^-1 Q_u``. If ``u + k`` is inside the bounds (or
    the knot is unbounded): ``K = -(Q_uu + mu I)^-1 Q_ux`` and the value update
    (`value_update`) into ``Vx``, ``Vxx``. Returns ``(status, d1, d2)``: status 0 done,
    1 the step leaves the bounds (the caller solves the box QP and calls
    `value_update`), -1 ``Q_uu + mu I`` is not positive definite.
    """
    nz = Qz.shape[0]
    nu = nz - ndx
    np.dot(Vxx, F, VF)
    np.dot(F.T, VF, Qzz)
    for a in range(nz):
        for b in range(nz):
            Qzz[a, b] += Lzz[a, b]
    np.dot(F.T, Vx, Qz)
    for a in range(nz):
        Qz[a] += Lz[a]
    # Cholesky of Quu + mu I (lower)
    for i in range(nu):
        for j in range(i + 1):
            s = Qzz[ndx + i, ndx + j]
            if i == j:
                s += mu
            for m in range(j):
                s -= L[i, m] * L[j, m]
            if i == j:
                if not s > 0.0:
                    return -1, 0.0, 0.0
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    # k = -(L L^T)^-1 Qu
    for i in range(nu):
        s = Qz[ndx + i]
        for m in range(i):
            s -= L[i, m] * k[m]
        k[i] = s / L[i, i]
    for i in range(nu - 1, -1, -1):
        s = k[i]
        for m in range(i + 1, nu):
            s -= L[m, i] * k[m]
        k[i] = s / L[i, i]
    for i in range(nu):
        k[i] = -k[i]
    if bounded:
        for i in range(nu):
            if k[i] < lo[i] - u[i] or k[i] > hi[i] - u[i]:
                return 1, 0.0, 0.0
    # K = -(L L^T)^-1 Qux
    for c in range(ndx):
        for i in range(nu):
            s = Qzz[ndx + i, c]
            for m in range(i):
                s -= L[i, m] * K[m, c]
            K[i, c] = s / L[i, i]
        for i in range(nu - 1, -1, -1):
            s = K[i, c]
            for m in range(i + 1, nu):
                s -= L[m, i] * K[m, c]
            K[i, c] = s / L[i, i]
    for i in range(nu):
        for c in range(ndx):
            K[i, c] = -K[i, c]
    d1, d2 = value_update(Qz, Qzz, ndx, k, K, Vx, Vxx, QuuK, tmp)
    return 0, d1, d2

@numba.njit(cache=True, nogil=True)
def value_update(Qz, Qzz, ndx, k, K, Vx, Vxx, QuuK, tmp):  # pragma: no cover - compiled
    """Value function of a knot with the unregularized Q_uu (Tassa 2012, eq. 11):
    ``Vx = Qx + K^T (Quu k + Qu) + Qux^T k``, ``Vxx = Qxx + K^T (Quu K + Qux) + Qux^T K``
    (symmetrized). Returns ``(k^T Q_u, 0.5 k^T Q_uu k)``."""
    nz = Qz.shape[0]
    nu = nz - ndx
    Quu = Qzz[ndx:, ndx:]
    Qux = Qzz[ndx:, :ndx]
    quu_k = np.zeros(nu)
    d1 = 0.0
    d2 = 0.0
    for i in range(nu):
        s = 0.0
        for j in range(nu):
            s += Quu[i, j] * k[j]
        quu_k[i] = s
        d1 += k[i] * Qz[ndx + i]
    for i in range(nu):
        d2 += 0.5 * k[i] * quu_k[i]
        quu_k[i] += Qz[ndx + i]
    # Vx = Qx + K^T (Quu k + Qu) + Qux^T k
    for c in range(ndx):
        s = Qz[c]
        for i in range(nu):
            s += K[i, c] * quu_k[i] + Qux[i, c] * k[i]
        Vx[c] = s
    # QuuK = Quu K + Qux
    np.dot(np.ascontiguousarray(Quu), K, QuuK)
    for i in range(nu):
        for c in range(ndx):
            QuuK[i, c] += Qux[i, c]
    # Vxx = Qxx + K^T QuuK + Qux^T K, symmetrized
    np.dot(K.T, QuuK, tmp)
    for a in range(ndx):
        for b in range(ndx):
            s = 0.0
            for i in range(nu):
                s += Qux[i, a] * K[i, b]
            tmp[a, b] += s + Qzz[a, b]
    for a in range(ndx):
        for b in range(a, ndx):
            v = 0.5 * (tmp[a, b] + tmp[b, a])
            Vxx[a, b] = v
            Vxx[b, a] = v
    return d1, d2
