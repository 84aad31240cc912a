"""The plant's inner integrator: linearly implicit Euler sub-steps, compiled with numba.

State per joint: q, q_dot, the fluid content of each chamber m_A, m_B (volume at reference
density [m^3]) and the spool (x, x'); plus the fluid content of the supply line m_s. Pressures
are functions of content and volume (linearised compressibility with bulk modulus beta):

    p = max(beta (m / V(q) - 1), p_vapour)        (V_A, V_B below)

so mass is conserved exactly by construction: dm/dt is the net inflow, nothing else.

Cylinders (Section 2.2): the stroke s(q) is zero at the lower joint limit and gamma > 0 inside
the limits, so a positive q_dot extends the cylinder and fills chamber A (rodless). Chamber
volumes with dead volumes V0: V_A = V0_A + A_1 s, V_B = V0_B + A_2 (s_max - s). Torque by
virtual work (F v = tau q_dot): tau = gamma (p_A A_1 - p_B A_2). Swing cylinders: gamma = 1 and
A_1 = A_2 = the displacement [m^3/rad].

Equations (per joint i; Gamma_A = gamma A_1, Gamma_B = gamma A_2):
    M(q) q_ddot = Gamma_A p_A - Gamma_B p_B - b(q, q_dot) - c_v q_dot - F_c tanh(q_dot / v_c)
    dp_A/dt = beta / V_A (Q_A - C_i (p_A - p_B) - C_e p_A - (1 + p_A / beta) Gamma_A q_dot)
    dp_B/dt = beta / V_B (Q_B + C_i (p_A - p_B) - C_e p_B + (1 + p_B / beta) Gamma_B q_dot)
    dp_s/dt = beta / V_s (Q_pump(p_s) - Q_relief(p_s) - n C_vl p_s - sum_i Q_P,i)
with Q_A, Q_B, Q_P,i (supply edge) the valve orifice flows (hydroarm_sim.valve), the pump and
relief characteristics of hydroarm_sim.pump, and b = Coriolis + gravity from Pinocchio (held over
one `dynamics_update` period, like M).

One sub-step h linearises the flows about the current state and solves the coupled linear system
for the increments of (q_dot, p_A, p_B, p_s) exactly: a 2x2 elimination per joint, then one 7x7
Cholesky solve (M + h D, SPD) with two right-hand sides, then a scalar equation for p_s. This is
Rosenbrock-Euler (linearly implicit Euler) restricted to the stiff couplings (orifice slopes,
compressibility, friction), so the step is stable well past the hydraulic natural periods and
the pressure time constants. Positions then move with the new velocity (symplectic Euler) and
stop hard at the joint limits (inelastic end stop, never passed). The chamber and supply
contents are advanced with the same linearised flows, and the pump, relief, return and leakage
volumes are accumulated from them, so the volume balance holds to rounding.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Every compiled function of the plant lives in this one file: numba's on-disk cache is keyed on
# the source file of the function it compiles, so a helper imported from another module could
# change without invalidating the cached `integrate`. hydroarm_sim.pump and hydroarm_sim.valve
# hold the same characteristics in plain numpy (readable reference; the tests compare both).

SHARPNESS = 16.0  # pump ramp corner sharpness k (hydroarm_sim.pump)


@njit(cache=True, inline="always")
def regularised_root(dp: float, a: float) -> tuple[float, float]:
    """(r(dp), r'(dp)) of hydroarm_sim.valve's regularised signed root, a [Pa]."""
    s = dp * dp + a * a
    q = s ** 0.25
    return dp / q, (0.5 * dp * dp + a * a) / (s * q)


@njit(cache=True, inline="always")
def softplus(z: float) -> tuple[float, float]:
    """(log(1 + e^z), its derivative sigmoid(z)), overflow-safe."""
    if z > 30.0:
        return z, 1.0
    e = math.exp(z)
    if z < -30.0:
        return e, e
    return math.log1p(e), e / (1.0 + e)


@njit(cache=True, inline="always")
def pump_flow(ps: float, p_set: float, q_max: float, droop: float) -> tuple[float, float]:
    """(Q_pump, dQ_pump/dp_s) of the compensated pump (hydroarm_sim.pump)."""
    z = (p_set - ps) / droop
    s1, d1 = softplus(SHARPNESS * z)
    s2, d2 = softplus(SHARPNESS * (z - 1.0))
    return q_max * (s1 - s2) / SHARPNESS, -q_max * (d1 - d2) / droop


@njit(cache=True, inline="always")
def relief_flow(ps: float, p_crack: float, gain: float, width: float) -> tuple[float, float]:
    """(Q_relief, dQ_relief/dp_s) of the relief valve (hydroarm_sim.pump)."""
    s, d = softplus((ps - p_crack) / width)
    return gain * width * s, gain * d


@njit(cache=True, inline="always")
def lever_and_stroke(q: float, linear: bool, b: float, c: float, phi: float,
                     q_lower: float, l_lower: float) -> tuple[float, float]:
    """(gamma(q) of eq 7 [m/rad] or 1 for swing joints, stroke s(q) [m or rad]).

    Linear: l = sqrt(b^2 + c^2 - 2 b c cos(q + phi)) (eq 4), gamma = b c sin(q + phi) / l
    (eq 7), s = l - l(q_lower). Swing (eqs 8-9): gamma = 1, s = q - q_lower.
    """
    if linear:
        beta = q + phi
        length = math.sqrt(b * b + c * c - 2.0 * b * c * math.cos(beta))
        return b * c * math.sin(beta) / length, length - l_lower
    return 1.0, q - q_lower


# Rows of the per-joint parameter matrix (NJP x n).
J_LIN, J_B, J_C, J_PHI, J_QLO, J_QHI, J_LLO, J_SMAX = 0, 1, 2, 3, 4, 5, 6, 7
J_A1, J_A2, J_V0A, J_V0B, J_K, J_CINT, J_CEXT, J_CVIS, J_FC, J_STUCK = (
    8, 9, 10, 11, 12, 13, 14, 15, 16, 17)
NJP = 18
# Scalar parameters.
S_BETA, S_VLINE, S_PT, S_PVAP, S_PSET, S_QMAX, S_DROOP = 0, 1, 2, 3, 4, 5, 6
S_PCRACK, S_KREL, S_WREL, S_AREG, S_CVL, S_VC = 7, 8, 9, 10, 11, 12
NSP = 13
# Accumulators and last flows.
A_E, A_VPUMP, A_VREL, A_VRET, A_VLEAK, A_QPUMP, A_QREL, A_QRET, A_QLEAK = range(9)
NACC = 9


@njit(cache=True)
def chamber_volumes(q: np.ndarray, jp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(V_A, V_B) [m^3] of every joint at q."""
    n = q.shape[0]
    va = np.empty(n)
    vb = np.empty(n)
    for i in range(n):
        _, s = lever_and_stroke(q[i], jp[J_LIN, i] > 0.5, jp[J_B, i], jp[J_C, i], jp[J_PHI, i],
                                jp[J_QLO, i], jp[J_LLO, i])
        va[i] = jp[J_V0A, i] + jp[J_A1, i] * s
        vb[i] = jp[J_V0B, i] + jp[J_A2, i] * (jp[J_SMAX, i] - s)
    return va, vb


@njit(cache=True, inline="always")
def _pressure(m: float, vol: float, beta: float, pvap: float) -> float:
    p = beta * (m / vol - 1.0)
    return p if p > pvap else pvap


@njit(cache=True)
def _solve_locked(abase: np.ndarray, r0: np.ndarray, r1: np.ndarray, locked: np.ndarray,
                  target: np.ndarray, a: np.ndarray, y0: np.ndarray, y1: np.ndarray) -> None:
    """Solve abase [y0 y1] = [r0 r1] (SPD, Cholesky), y0_j = target_j and y1_j = 0 if locked."""
    n = r0.shape[0]
    for r in range(n):
        y0[r] = r0[r]
        y1[r] = r1[r]
        for c in range(n):
            a[r, c] = abase[r, c]
    for j in range(n):
        if not locked[j]:
            continue
        for r in range(n):
            if r != j:
                y0[r] -= a[r, j] * target[j]
                a[r, j] = 0.0
                a[j, r] = 0.0
        a[j, j] = 1.0
        y0[j] = target[j]
        y1[j] = 0.0
    for j in range(n):  # Cholesky, lower triangle in place
        sdiag = a[j, j]
        for kk in range(j):
            sdiag -= a[j, kk] * a[j, kk]
        ljj = math.sqrt(sdiag)
        a[j, j] = ljj
        for r in range(j + 1, n):
            sv = a[r, j]
            for kk in range(j):
                sv -= a[r, kk] * a[j, kk]
            a[r, j] = sv / ljj
    for r in range(n):  # forward
        s0 = y0[r]
        s1 = y1[r]
        for kk in range(r):
            s0 -= a[r, kk] * y0[kk]
            s1 -= a[r, kk] * y1[kk]
        y0[r] = s0 / a[r, r]
        y1[r] = s1 / a[r, r]
    for r in range(n - 1, -1, -1):  # backward
        s0 = y0[r]
        s1 = y1[r]
        for kk in range(r + 1, n):
            s0 -= a[kk, r] * y0[kk]
            s1 -= a[kk, r] * y1[kk]
        y0[r] = s0 / a[r, r]
        y1[r] = s1 / a[r, r]


@njit(cache=True)
def integrate(n_sub: int, h: float, jp: np.ndarray, sp: np.ndarray, mass: np.ndarray,
              bias: np.ndarray, u: np.ndarray, phi: np.ndarray, gam: np.ndarray,
              q: np.ndarray, v: np.ndarray, ma: np.ndarray, mb: np.ndarray, pa: np.ndarray,
              pb: np.ndarray, xs: np.ndarray, xd: np.ndarray, sup: np.ndarray,
              acc: np.ndarray, qa_out: np.ndarray, qb_out: np.ndarray) -> None:
    """Advance the plant state arrays in place by n_sub sub-steps of h [s].

    sup = [m_s, p_s]; acc holds the accumulators (A_*); qa_out/qb_out receive the last valve
    flows into chambers A and B [m^3/s].
    """
    n = q.shape[0]
    beta = sp[S_BETA]
    pt = sp[S_PT]
    pvap = sp[S_PVAP]
    areg = sp[S_AREG]
    vc = sp[S_VC]
    cs = beta / sp[S_VLINE]
    # work arrays
    ga = np.empty(n)
    gb = np.empty(n)
    d_a = np.empty((n, 3))  # dp_A = d_a[0] + d_a[1] dv + d_a[2] dps
    d_b = np.empty((n, 3))
    fa = np.empty(n)
    fb = np.empty(n)
    caa = np.empty(n)
    cab = np.empty(n)
    cas = np.empty(n)
    cba = np.empty(n)
    cbb = np.empty(n)
    cbs = np.empty(n)
    qp = np.empty(n)
    qpa = np.empty(n)
    qpb = np.empty(n)
    qps = np.empty(n)
    qt = np.empty(n)
    qta = np.empty(n)
    qtb = np.empty(n)
    cvis = np.empty(n)
    rhs0 = np.empty(n)
    rhs1 = np.empty(n)
    amat = np.empty((n, n))
    abase = np.empty((n, n))
    y0 = np.empty(n)
    y1 = np.empty(n)
    locked = np.zeros(n, dtype=np.bool_)
    target = np.zeros(n)
    dv = np.empty(n)
    dpa = np.empty(n)
    dpb = np.empty(n)
    for _ in range(n_sub):
        ps = sup[1]
        # ---- spool (exact ZOH), travel limit |x| <= 1, stuck spools do not move
        for i in range(n):
            if jp[J_STUCK, i] > 0.5:
                xd[i] = 0.0
                continue
            x0 = xs[i]
            x1 = xd[i]
            nx = phi[0, 0] * x0 + phi[0, 1] * x1 + gam[0] * u[i]
            nd = phi[1, 0] * x0 + phi[1, 1] * x1 + gam[1] * u[i]
            if nx > 1.0:
                nx = 1.0
                nd = 0.0
            elif nx < -1.0:
                nx = -1.0
                nd = 0.0
            xs[i] = nx
            xd[i] = nd
        # ---- supply node: pump, relief, valve null leakage
        qpump, dqpump = pump_flow(ps, sp[S_PSET], sp[S_QMAX], sp[S_DROOP])
        qrel, dqrel = relief_flow(ps, sp[S_PCRACK], sp[S_KREL], sp[S_WREL])
        qvl = n * sp[S_CVL] * (ps - pt)
        dqvl = n * sp[S_CVL]
        fs = qpump - qrel - qvl
        dfs = dqpump - dqrel - dqvl
        # ---- per joint: orifice flows, chamber equations, 2x2 elimination
        for i in range(n):
            gamma, s = lever_and_stroke(q[i], jp[J_LIN, i] > 0.5, jp[J_B, i], jp[J_C, i],
                                        jp[J_PHI, i], jp[J_QLO, i], jp[J_LLO, i])
            a1 = jp[J_A1, i]
            a2 = jp[J_A2, i]
            ga[i] = gamma * a1
            gb[i] = gamma * a2
            va = jp[J_V0A, i] + a1 * s
            vb = jp[J_V0B, i] + a2 * (jp[J_SMAX, i] - s)
            k = jp[J_K, i]
            x = xs[i]
            p_a = pa[i]
            p_b = pb[i]
            if x >= 0.0:
                r1, dr1 = regularised_root(ps - p_a, areg)
                r2, dr2 = regularised_root(p_b - pt, areg)
                kx = k * x
                qp[i] = kx * r1
                qps[i] = kx * dr1
                qpa[i] = -kx * dr1
                qpb[i] = 0.0
                qt[i] = kx * r2
                qta[i] = 0.0
                qtb[i] = kx * dr2
                qa = qp[i]
                qaa = qpa[i]
                qas = qps[i]
                qb = -qt[i]
                qbb = -qtb[i]
                qbs = 0.0
            else:
                r1, dr1 = regularised_root(ps - p_b, areg)
                r2, dr2 = regularised_root(p_a - pt, areg)
                kx = -k * x
                qp[i] = kx * r1
                qps[i] = kx * dr1
                qpa[i] = 0.0
                qpb[i] = -kx * dr1
                qt[i] = kx * r2
                qta[i] = kx * dr2
                qtb[i] = 0.0
                qa = -qt[i]
                qaa = -qta[i]
                qas = 0.0
                qb = qp[i]
                qbb = qpb[i]
                qbs = qps[i]
            qa_out[i] = qa
            qb_out[i] = qb
            ci = jp[J_CINT, i]
            ce = jp[J_CEXT, i]
            fa[i] = qa - ci * (p_a - p_b) - ce * (p_a - pt)
            fb[i] = qb + ci * (p_a - p_b) - ce * (p_b - pt)
            caa[i] = qaa - ci - ce
            cab[i] = ci
            cas[i] = qas
            cba[i] = ci
            cbb[i] = qbb - ci - ce
            cbs[i] = qbs
            # cavitating chambers are soft: their pressure stays at p_vapour this sub-step
            ha = h * beta / va if beta * (ma[i] / va - 1.0) > pvap else 0.0
            hb = h * beta / vb if beta * (mb[i] / vb - 1.0) > pvap else 0.0
            ka = (1.0 + p_a / beta) * ga[i]
            kb = (1.0 + p_b / beta) * gb[i]
            a11 = 1.0 - ha * caa[i]
            a12 = -ha * cab[i]
            a21 = -hb * cba[i]
            a22 = 1.0 - hb * cbb[i]
            det = a11 * a22 - a12 * a21
            # three right-hand sides: constant, per unit dv_i, per unit dp_s
            r0a = ha * (fa[i] - ka * v[i])
            r0b = hb * (fb[i] + kb * v[i])
            rva = -ha * ka
            rvb = hb * kb
            rsa = ha * cas[i]
            rsb = hb * cbs[i]
            d_a[i, 0] = (a22 * r0a - a12 * r0b) / det
            d_b[i, 0] = (a11 * r0b - a21 * r0a) / det
            d_a[i, 1] = (a22 * rva - a12 * rvb) / det
            d_b[i, 1] = (a11 * rvb - a21 * rva) / det
            d_a[i, 2] = (a22 * rsa - a12 * rsb) / det
            d_b[i, 2] = (a11 * rsb - a21 * rsa) / det
            # friction: viscous plus Coulomb as a secant (always dissipative) damping
            vi = v[i]
            if abs(vi) > 1e-9 * vc:
                cf = jp[J_FC, i] * math.tanh(vi / vc) / vi
            else:
                cf = jp[J_FC, i] / vc
            cvis[i] = jp[J_CVIS, i] + cf
            tau0 = ga[i] * p_a - gb[i] * p_b - bias[i] - cvis[i] * vi
            rhs0[i] = h * (tau0 + ga[i] * d_a[i, 0] - gb[i] * d_b[i, 0])
            rhs1[i] = h * (ga[i] * d_a[i, 2] - gb[i] * d_b[i, 2])
            # supply node loses the supply-edge flow of this valve
            fs -= qp[i]
            dfs -= qps[i]
        # ---- mechanics: (M + h D) dv = rhs0 + rhs1 dps, then the scalar p_s equation; a joint
        # that would pass its limit is locked (arrives exactly at the stop) and all re-solved,
        # so the end-stop reaction enters every joint through M, as a rigid stop's would
        for r in range(n):
            for c in range(n):
                abase[r, c] = mass[r, c]
            abase[r, r] += h * (cvis[r] - ga[r] * d_a[r, 1] + gb[r] * d_b[r, 1])
            locked[r] = False
        dps = 0.0
        for _it in range(n + 1):
            _solve_locked(abase, rhs0, rhs1, locked, target, amat, y0, y1)
            num = fs
            den = dfs
            for i in range(n):
                al_a = d_a[i, 0] + d_a[i, 1] * y0[i]
                be_a = d_a[i, 1] * y1[i] + d_a[i, 2]
                al_b = d_b[i, 0] + d_b[i, 1] * y0[i]
                be_b = d_b[i, 1] * y1[i] + d_b[i, 2]
                num -= qpa[i] * al_a + qpb[i] * al_b
                den -= qpa[i] * be_a + qpb[i] * be_b
            dps = h * cs * num / (1.0 - h * cs * den)
            changed = False
            for i in range(n):
                if locked[i]:
                    continue
                qn = q[i] + h * (v[i] + y0[i] + y1[i] * dps)
                if qn > jp[J_QHI, i]:
                    locked[i] = True
                    target[i] = (jp[J_QHI, i] - q[i]) / h - v[i]
                    changed = True
                elif qn < jp[J_QLO, i]:
                    locked[i] = True
                    target[i] = (jp[J_QLO, i] - q[i]) / h - v[i]
                    changed = True
            if not changed:
                break
        for i in range(n):
            rhs0[i] = y0[i]
            rhs1[i] = y1[i]
        # ---- back-substitute, advance contents with the same linearised flows
        vol_ret = 0.0
        vol_leak = 0.0
        flow_sup = 0.0
        for i in range(n):
            dv[i] = rhs0[i] + rhs1[i] * dps
            dpa[i] = d_a[i, 0] + d_a[i, 1] * dv[i] + d_a[i, 2] * dps
            dpb[i] = d_b[i, 0] + d_b[i, 1] * dv[i] + d_b[i, 2] * dps
            ma[i] += h * (fa[i] + caa[i] * dpa[i] + cab[i] * dpb[i] + cas[i] * dps)
            mb[i] += h * (fb[i] + cba[i] * dpa[i] + cbb[i] * dpb[i] + cbs[i] * dps)
            flow_sup += qp[i] + qpa[i] * dpa[i] + qpb[i] * dpb[i] + qps[i] * dps
            vol_ret += qt[i] + qta[i] * dpa[i] + qtb[i] * dpb[i]
            ce = jp[J_CEXT, i]
            vol_leak += ce * (pa[i] + dpa[i] - pt) + ce * (pb[i] + dpb[i] - pt)
        qpump_n = qpump + dqpump * dps
        qrel_n = qrel + dqrel * dps
        qvl_n = qvl + dqvl * dps
        sup[0] += h * (qpump_n - qrel_n - qvl_n - flow_sup)
        acc[A_E] += h * (ps + dps) * qpump_n
        acc[A_VPUMP] += h * qpump_n
        acc[A_VREL] += h * qrel_n
        acc[A_VRET] += h * vol_ret
        acc[A_VLEAK] += h * (qvl_n + vol_leak)
        acc[A_QPUMP] = qpump_n
        acc[A_QREL] = qrel_n
        acc[A_QRET] = vol_ret
        acc[A_QLEAK] = qvl_n + vol_leak
        # ---- positions (symplectic Euler), hard end stops, pressures from contents
        for i in range(n):
            vn = v[i] + dv[i]
            qn = q[i] + h * vn
            if qn >= jp[J_QHI, i]:
                qn = jp[J_QHI, i]
                if vn > 0.0:
                    vn = 0.0
            elif qn <= jp[J_QLO, i]:
                qn = jp[J_QLO, i]
                if vn < 0.0:
                    vn = 0.0
            q[i] = qn
            v[i] = vn
        for i in range(n):
            _, s = lever_and_stroke(q[i], jp[J_LIN, i] > 0.5, jp[J_B, i], jp[J_C, i],
                                    jp[J_PHI, i], jp[J_QLO, i], jp[J_LLO, i])
            pa[i] = _pressure(ma[i], jp[J_V0A, i] + jp[J_A1, i] * s, beta, pvap)
            pb[i] = _pressure(mb[i], jp[J_V0B, i] + jp[J_A2, i] * (jp[J_SMAX, i] - s), beta,
                              pvap)
        sup[1] = _pressure(sup[0], sp[S_VLINE], beta, pvap)
