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
from typing import NamedTuple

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


class JointParams(NamedTuple):
    """Per-joint plant parameters, each an array over the n joints (SI). A NamedTuple of arrays
    is a struct numba compiles against (typed by field), so the kernel reads `jp.area_a[i]`
    instead of rows of a matrix addressed by index constants. The arrays are the plant's own:
    faults change entries in place (`stuck`, `internal_leakage`)."""

    linear: np.ndarray  # bool: linear cylinder on a guide-bar mechanism (eqs 4-7), else swing
    b: np.ndarray  # [m] Table 2 (0 for swing joints)
    c: np.ndarray  # [m]
    phi: np.ndarray  # [rad]
    q_lower: np.ndarray  # [rad] Table 1 limits: the hard end stops
    q_upper: np.ndarray  # [rad]
    length_lower: np.ndarray  # [m] l(q_lower) (linear) or q_lower (swing): zero stroke
    stroke_max: np.ndarray  # [m or rad] stroke at q_upper
    area_a: np.ndarray  # A_1, rodless [m^2] (swing: displacement [m^3/rad])
    area_b: np.ndarray  # A_2, rod side
    dead_volume_a: np.ndarray  # V0_A [m^3]
    dead_volume_b: np.ndarray  # V0_B [m^3]
    flow_coefficient: np.ndarray  # valve k [m^3/s/sqrt(Pa)] at full opening
    internal_leakage: np.ndarray  # C_i [m^3/s/Pa]
    external_leakage: np.ndarray  # C_e [m^3/s/Pa]
    viscous: np.ndarray  # c_v [N m s/rad]
    coulomb: np.ndarray  # F_c [N m]
    stuck: np.ndarray  # bool: the spool does not move (fault)

    def copy(self) -> JointParams:
        """A copy whose arrays can be changed without touching these (the plant's reset)."""
        return JointParams(*(a.copy() for a in self))


class SupplyParams(NamedTuple):
    """Scalar plant parameters (SI); immutable: the plant replaces it (`_replace`) when the supply
    settings change or a fault lowers Q_max."""

    bulk_modulus: float  # beta [Pa]
    line_volume: float  # V_s [m^3]
    tank_pressure: float  # p_T [Pa]
    vapour_pressure: float  # [Pa]
    pressure_setpoint: float  # [Pa]
    q_max: float  # pump maximum flow [m^3/s]
    pump_droop: float  # [Pa]
    relief_crack: float  # [Pa]
    relief_gain: float  # [m^3/s/Pa]
    relief_width: float  # [Pa]
    root_regularisation: float  # a of the regularised root [Pa]
    null_leakage: float  # valve null leakage P->T per valve [m^3/s/Pa]
    coulomb_velocity: float  # v_c of F_c tanh(q_dot / v_c) [rad/s]


class PlantArrays(NamedTuple):
    """The state arrays `integrate` advances in place (SI), and the outputs it writes."""

    q: np.ndarray  # [rad]
    v: np.ndarray  # q_dot [rad/s]
    m_a: np.ndarray  # chamber A content [m^3 at reference density]
    m_b: np.ndarray  # chamber B content
    p_a: np.ndarray  # [Pa]
    p_b: np.ndarray  # [Pa]
    x: np.ndarray  # spool position [-1, 1]
    x_dot: np.ndarray  # spool velocity [1/s]
    supply: np.ndarray  # [m_s, p_s]: supply line content and pressure
    acc: np.ndarray  # accumulators and last flows, indexed by A_* below
    flow_a: np.ndarray  # out: last valve flow into chamber A [m^3/s]
    flow_b: np.ndarray  # out: last valve flow into chamber B [m^3/s]


# Accumulators and last flows (PlantArrays.acc): energy, volumes, flows.
A_E, A_VPUMP, A_VREL, A_VRET, A_VLEAK, A_QPUMP, A_QREL, A_QRET, A_QLEAK = range(9)
NACC = 9


@njit(cache=True)
def chamber_volumes(q: np.ndarray, jp: JointParams) -> tuple[np.ndarray, np.ndarray]:
    """(V_A, V_B) [m^3] of every joint at q."""
    n = q.shape[0]
    va = np.empty(n)
    vb = np.empty(n)
    for i in range(n):
        _, s = lever_and_stroke(q[i], jp.linear[i], jp.b[i], jp.c[i], jp.phi[i], jp.q_lower[i],
                                jp.length_lower[i])
        va[i] = jp.dead_volume_a[i] + jp.area_a[i] * s
        vb[i] = jp.dead_volume_b[i] + jp.area_b[i] * (jp.stroke_max[i] - s)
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


def integrate(n_sub: int, h: float, jp: JointParams, sp: SupplyParams, mass: np.ndarray,
              bias: np.ndarray, u: np.ndarray, phi: np.ndarray, gam: np.ndarray,
              state: PlantArrays, *, compiled: bool = True) -> None:
    """Advance the plant state arrays in place by n_sub sub-steps of h [s].

    Inputs held over the call: the mass matrix M and bias b (Pinocchio), the valve commands u
    and the spool's exact discretisation (phi, gam) for h. `state.acc` holds the accumulators
    (A_*); `state.flow_a`/`flow_b` receive the last valve flows into chambers A and B [m^3/s].
    `compiled=False` runs the same kernel in CPython (bench/bench_sim.py's baseline).

    The structs go to the compiled kernel as plain tuples and are rebuilt there (free in
    compiled code): numba's per-call type dispatch of the three NamedTuples (43 fields) costs
    ~5 us a call, of plain tuples ~0.2 us more than the 21 positional arrays it replaced
    (docs/simulator.md, "Kernel parameters").
    """
    kernel = _substeps if compiled else _substeps.py_func
    kernel(n_sub, h, tuple(jp), tuple(sp), mass, bias, u, phi, gam, tuple(state))


@njit(cache=True)
def named_substeps(n_sub: int, h: float, jp: JointParams, sp: SupplyParams, mass: np.ndarray,
                   bias: np.ndarray, u: np.ndarray, phi: np.ndarray, gam: np.ndarray,
                   state: PlantArrays) -> None:
    """`integrate` with the NamedTuples given to numba's dispatch as they are (bench/bench_sim.py
    times it against `integrate`: the reason for the plain tuples)."""
    _substeps(n_sub, h, tuple(jp), tuple(sp), mass, bias, u, phi, gam, tuple(state))


@njit(cache=True)
def _substeps(n_sub: int, h: float, joint_params: tuple, supply_params: tuple,
              mass: np.ndarray, bias: np.ndarray, u: np.ndarray, phi: np.ndarray,
              gam: np.ndarray, arrays: tuple) -> None:
    """`integrate`'s compiled body; the tuples are JointParams, SupplyParams, PlantArrays."""
    jp = JointParams(*joint_params)
    sp = SupplyParams(*supply_params)
    state = PlantArrays(*arrays)
    q, v, ma, mb = state.q, state.v, state.m_a, state.m_b
    pa, pb, xs, xd = state.p_a, state.p_b, state.x, state.x_dot
    sup, acc, qa_out, qb_out = state.supply, state.acc, state.flow_a, state.flow_b
    n = q.shape[0]
    beta = sp.bulk_modulus
    pt = sp.tank_pressure
    pvap = sp.vapour_pressure
    areg = sp.root_regularisation
    vc = sp.coulomb_velocity
    cs = beta / sp.line_volume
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
            if jp.stuck[i]:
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
        qpump, dqpump = pump_flow(ps, sp.pressure_setpoint, sp.q_max, sp.pump_droop)
        qrel, dqrel = relief_flow(ps, sp.relief_crack, sp.relief_gain, sp.relief_width)
        qvl = n * sp.null_leakage * (ps - pt)
        dqvl = n * sp.null_leakage
        fs = qpump - qrel - qvl
        dfs = dqpump - dqrel - dqvl
        # ---- per joint: orifice flows, chamber equations, 2x2 elimination
        for i in range(n):
            gamma, s = lever_and_stroke(q[i], jp.linear[i], jp.b[i], jp.c[i],
                                        jp.phi[i], jp.q_lower[i], jp.length_lower[i])
            a1 = jp.area_a[i]
            a2 = jp.area_b[i]
            ga[i] = gamma * a1
            gb[i] = gamma * a2
            va = jp.dead_volume_a[i] + a1 * s
            vb = jp.dead_volume_b[i] + a2 * (jp.stroke_max[i] - s)
            k = jp.flow_coefficient[i]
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
            ci = jp.internal_leakage[i]
            ce = jp.external_leakage[i]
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
                cf = jp.coulomb[i] * math.tanh(vi / vc) / vi
            else:
                cf = jp.coulomb[i] / vc
            cvis[i] = jp.viscous[i] + cf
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
                if qn > jp.q_upper[i]:
                    locked[i] = True
                    target[i] = (jp.q_upper[i] - q[i]) / h - v[i]
                    changed = True
                elif qn < jp.q_lower[i]:
                    locked[i] = True
                    target[i] = (jp.q_lower[i] - q[i]) / h - v[i]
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
            ce = jp.external_leakage[i]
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
            if qn >= jp.q_upper[i]:
                qn = jp.q_upper[i]
                if vn > 0.0:
                    vn = 0.0
            elif qn <= jp.q_lower[i]:
                qn = jp.q_lower[i]
                if vn < 0.0:
                    vn = 0.0
            q[i] = qn
            v[i] = vn
        for i in range(n):
            _, s = lever_and_stroke(q[i], jp.linear[i], jp.b[i], jp.c[i],
                                    jp.phi[i], jp.q_lower[i], jp.length_lower[i])
            pa[i] = _pressure(ma[i], jp.dead_volume_a[i] + jp.area_a[i] * s, beta, pvap)
            pb[i] = _pressure(mb[i], jp.dead_volume_b[i] + jp.area_b[i] * (jp.stroke_max[i] - s),
                              beta, pvap)
        sup[1] = _pressure(sup[0], sp.line_volume, beta, pvap)
