"""Compiled hot loops of the pilot-relay MPC (:mod:`airbrake_ros.core.control.pilot_mpc`).

The candidate plans' nonlinear simulation and score and the QP's set-up, as numba
functions on arrays (doc/mpc.md, section 11.5: a QP sample's time is spread over some 55
numpy calls per QP and 4-9 simulated candidates, none more than a fifth of it; only a
compiled kernel takes a constant factor off all of them). The arithmetic is the Python
methods' of :class:`~airbrake_ros.core.control.pilot_mpc.PilotMpc`, operation for
operation (no fast-math, so no reordering): the simulation and the score give the same
bits; the QP set-up builds the prediction matrices by the recurrence
:math:`M_b(i) = a_i M_b(i-1) + V(i)` (Eq. 12-14) instead of the transition matrix, which
changes the QP's rounding only.

``cache=True`` writes the machine code next to this file (``__pycache__``); the first
process compiles (a few seconds), later ones load it (``tools/setup_env.sh`` compiles once
after the editable install). numba is imported by :func:`load`, when an MPC is built, not
with this module. Without numba :func:`load` says so in one log line and answers false,
and the MPC keeps its pure-Python methods (the same results).
"""

from __future__ import annotations

import logging

import numpy as np

_log = logging.getLogger(__name__)

__all__ = ["load", "simulate_and_score", "qp_setup", "warm_up"]

#: whether the kernels below are compiled: None until :func:`load` (numba is imported
#: only by a process that builds an MPC: importing it costs about a second)
COMPILED: bool | None = None

# the compiled functions, callees first (a kernel calls the compiled form of the others)
_KERNELS = ("_clipped_move", "_pilot_path", "_lag_cell", "_chamber_step", "_chamber_path",
            "_score_sums", "simulate_and_score", "_qp_prediction", "_qp_cost",
            "_qp_sample_rows", "_qp_capacity_rows", "qp_setup")


def load() -> bool:
    """Compile the kernels with numba (``cache=True``: from the cache next to this file
    after the first process) and run each once, so that the first sample does not pay
    for it; without numba the Python functions stay, with one log line. Whether they are
    compiled; later calls only answer."""
    global COMPILED
    if COMPILED is not None:
        return COMPILED
    try:
        import numba
    except ImportError:
        COMPILED = False
        _log.warning("numba is not installed: the pilot-relay MPC runs its pure-Python "
                     "loops (the same results, two to three times the compute time)")
        return False
    namespace = globals()
    for name in _KERNELS:
        namespace[name] = numba.njit(cache=True)(namespace[name])
    COMPILED = True
    warm_up()
    return True


# the relay modes of pilot_relay (CHARGE, EXHAUST, CLOSED, CHARGE_FULL, EXHAUST_FULL)
_CHARGE, _EXHAUST, _CLOSED, _CHARGE_FULL, _EXHAUST_FULL = 1, -1, 0, 2, -2


def _clipped_move(w, pp, inv, cells, cap, nonnegative):
    """A move clipped to the solenoids' capacity at the pilot (PilotMpc._pilot_path)."""
    x = pp * inv
    i = 0 if x <= 0.0 else (cells - 1 if x >= cells else int(x))
    f = x - i
    if w > 0.0 and nonnegative:
        cs = cap[0, i] + f * cap[2, i]
        if w > cs:
            w = cs
    elif w < 0.0 and nonnegative:
        ce = cap[1, i] + f * cap[3, i]
        if w < -ce:
            w = -ce
    else:
        cs = cap[0, i] + f * cap[2, i]
        if w > cs:
            w = cs
        else:
            ce = cap[1, i] + f * cap[3, i]
            if w < -ce:
                w = -ce
    return w


def _pilot_path(moves, pp, s, stage, cap, nonnegative, realised, pilots):
    """PilotMpc._pilot_path: the realised moves and the pilot they make."""
    keep, phi, eps, gain, top = stage[0], stage[1], stage[2], stage[3], stage[4]
    inv = stage[5]
    cells = int(stage[6])
    for k in range(moves.shape[0]):
        w = moves[k]
        if not (w == 0.0 and nonnegative):
            w = _clipped_move(w, pp, inv, cells, cap, nonnegative)
        realised[k] = w
        pp1 = pp + keep * w + phi * s
        pp = 0.0 if pp1 < 0.0 else (top if pp1 > top else pp1)
        pilots[k] = pp
        s = eps * s + gain * w


def _lag_cell(pb, inv, cells):
    """The lag table's cell and the fraction in it (RelayChamberModel.step's rule)."""
    x = pb * inv
    if x <= 0.0:
        return 0, 0.0
    if x >= cells:
        return cells - 1, 1.0
    i = int(x)
    return i, x - i


def _chamber_step(pp, pp1, pb, chamber, lag):
    """One sample of RelayChamberModel.step (one sub-step) outside the dead band."""
    dc, de, bc, be = chamber[2], chamber[3], chamber[4], chamber[5]
    dq = pp1 - pp
    lead = pp + 0.5 * dq - pb
    if lead > dc or lead < -de:
        i, f = _lag_cell(pb, chamber[0], int(chamber[1]))
        if lead > dc:
            if lead - dc >= bc:
                pb += bc * (lag[2, i] + f * lag[8, i])
            else:
                a = lag[0, i] + f * lag[6, i]
                pb = a * pb + (1.0 - a) * (pp - dc) + (lag[1, i] + f * lag[7, i]) * dq
        elif lead + de <= -be:
            pb -= be * (lag[5, i] + f * lag[11, i])
        else:
            a = lag[3, i] + f * lag[9, i]
            pb = a * pb + (1.0 - a) * (pp + de) + (lag[4, i] + f * lag[10, i]) * dq
    return pb


def _chamber_path(pp, pb, drift_step, pilots, chamber, lag, chambers, modes):
    """PilotMpc._chamber_path: the chamber behind the pilot path and the modes."""
    dc, de = chamber[2], chamber[3]
    full_c, full_e = dc + chamber[4], de + chamber[5]
    for k in range(pilots.shape[0]):
        pp1 = pilots[k]
        pb += drift_step
        lead = 0.5 * (pp + pp1) - pb
        if lead > dc:
            modes[k] = _CHARGE_FULL if lead >= full_c else _CHARGE
        elif lead < -de:
            modes[k] = _EXHAUST_FULL if lead <= -full_e else _EXHAUST
        else:
            modes[k] = _CLOSED
            chambers[k] = pb
            pp = pp1
            continue
        pb = _chamber_step(pp, pp1, pb, chamber, lag)
        chambers[k] = pb
        pp = pp1


def _score_sums(realised, chambers, r, sigma, small, last, guarded, allow):
    """The loops of PilotMpc._score: (sum of squared errors, sum of squared moves,
    worst overshoot beyond the allowance, solenoid openings)."""
    cost = 0.0
    moves_sq = 0.0
    openings = 0
    m = min(chambers.shape[0], r.shape[0])
    for k in range(m):
        e = chambers[k] - r[k]
        cost += e * e
        w = realised[k]
        if w:
            moves_sq += w * w
            d = 0 if abs(w) < small else (1 if w > 0.0 else -1)
            if d and d != last:
                openings += 1
            last = d
        else:
            last = 0
    worst = 0.0
    if guarded:
        for k in range(min(m, sigma.shape[0])):
            si = sigma[k]
            if si:
                v = si * (chambers[k] - r[k]) - allow
                if v > worst:
                    worst = v
    return cost, moves_sq, worst, openings


def simulate_and_score(moves, pp, s, pb, drift_step, stage, cap, nonnegative, chamber,
                       lag, r, sigma, small, last, guarded, allow, realised, pilots,
                       chambers, modes):
    """PilotMpc._pilot_path, _chamber_path and the loops of _score in one call.

    ``stage`` = (1 - phi, phi, eps, 1 - eps, supply, 1/spacing, cells) of the capacity
    table, ``cap`` its rows (charge, exhaust, their steps); ``chamber`` = (1/spacing,
    cells, delta_c, delta_e, B_c, B_e) of the lag table, ``lag`` its rows (a_c, c_c, r_c,
    a_e, c_e, r_e, then their steps). Writes the realised moves, the pilot, the chamber
    and the modes into the four output arrays; returns :func:`_score_sums` against the
    reference ``r`` (empty: zeros).
    """
    _pilot_path(moves, pp, s, stage, cap, nonnegative, realised, pilots)
    _chamber_path(pp, pb, drift_step, pilots, chamber, lag, chambers, modes)
    return _score_sums(realised, chambers, r, sigma, small, last, guarded, allow)


def _qp_prediction(sched_chamber, qp_modes, pp0, s0, pb0, drift, dt, chamber, lag, mp,
                   mp_before, carry_gain, carry_before):
    """The chamber's prediction p_b(i+1) = M_b(i) U + c_b(i) of a QP (Eq. 12-14 with the
    band coefficients at the schedule, RelayChamberModel.band_coefficients), by the
    recurrence M_b(i) = a_i M_b(i-1) + V(i); per sample the band row's side and limit."""
    P, nm = mp.shape[0], mp.shape[1]
    cells_b = int(chamber[1])
    dc, de, bc, be = chamber[2], chamber[3], chamber[4], chamber[5]
    mb = np.empty((P, nm))
    cb = np.empty(P)
    side = np.empty(P)
    limit = np.empty(P)
    for i in range(P):
        j, f = _lag_cell(sched_chamber[i], chamber[0], cells_b)
        if qp_modes[i] == _CHARGE:
            a = lag[0, j] + f * lag[6, j]
            c = lag[1, j] + f * lag[7, j]
            off, side[i], limit[i] = dc, -1.0, bc + dc
        else:
            a = lag[3, j] + f * lag[9, j]
            c = lag[4, j] + f * lag[10, j]
            off, side[i], limit[i] = -de, 1.0, be + de
        # v = (1 - a - c) p_p(i) + c p_p(i+1) - (1 - a) o (+ the drift through the lag)
        g = 1.0 - a - c
        cp = pp0 + carry_gain[i] * s0
        cpb = pp0 + carry_before[i] * s0
        v_const = g * cpb + c * cp - (1.0 - a) * off + drift * dt * a
        cb[i] = a * (pb0 if i == 0 else cb[i - 1]) + v_const
        for q in range(nm):
            v = g * mp_before[i, q] + c * mp[i, q]
            mb[i, q] = v if i == 0 else a * mb[i - 1, q] + v
    return mb, cb, side, limit


def _qp_cost(mb, cb, r, t_err, terminal_outer, terminal_row, move_penalty, quad, lin):
    """G and a of quadprog (a = -gradient): tracking, moves, terminal rest pressure and
    the slacks' weights."""
    P, nm = mb.shape[0], mb.shape[1]
    hess = np.zeros((nm + 2, nm + 2))
    neg_grad = np.empty(nm + 2)
    for p in range(nm):
        for q in range(nm):
            acc = 0.0
            for i in range(P):
                acc += mb[i, p] * mb[i, q]
            hess[p, q] = 2.0 * (acc + terminal_outer[p, q]) + move_penalty[p, q]
        acc = 0.0
        for i in range(P):
            acc += mb[i, p] * (cb[i] - r[i])
        neg_grad[p] = -(2.0 * (acc + terminal_row[p] * t_err))
    hess[nm, nm] = hess[nm + 1, nm + 1] = 2.0 * quad
    neg_grad[nm] = neg_grad[nm + 1] = -lin
    return hess, neg_grad


def _qp_sample_rows(mb, cb, r, sigma, guarded, allow, side, limit, mp, pp0, s0,
                    carry_gain, cmat, bounds):
    """Per sample the no-overshoot column (sigma 0: the redundant s_os >= -eps_os) and
    the relay-band column of C (one column per constraint), and their bounds."""
    P, nm = mb.shape[0], mb.shape[1]
    for i in range(P):
        cmat[nm, i] = 1.0
        if guarded:
            si = sigma[i]
            for q in range(nm):
                cmat[q, i] = -si * mb[i, q]
            bounds[i] = si * (cb[i] - r[i]) - allow
        else:
            bounds[i] = -allow
        col = P + i
        cmat[nm + 1, col] = 1.0
        sd = side[i]
        for q in range(nm):
            cmat[q, col] = sd * (mp[i, q] - mb[i, q])
        bounds[col] = -sd * ((pp0 + carry_gain[i] * s0) - cb[i]) - limit[i]


def _qp_capacity_rows(sched_pilot, pp0, s0, cap_grid, cap, mp_before, carry_before,
                      block_start, cmat, bounds):
    """What the solenoids can do from the linearised pilot at each block's start:
    w_j <= cs + ds (p - p_bar), w_j >= -(ce + de (p - p_bar)) (PilotMpc._qp_constraints,
    PilotStage.capacity_with_slope's cell rule)."""
    nm = block_start.shape[0]
    first = cmat.shape[1] - 2 - 2 * nm
    cells = int(cap_grid[0])
    grid_step = cap_grid[1]
    for j in range(nm):
        i0 = block_start[j]
        p_bar = sched_pilot[i0] if j else pp0
        x = p_bar / grid_step
        if x <= 0.0:
            k, f = 0, 0.0
        else:
            k = int(x)
            if k >= cells:
                k, f = cells - 1, 1.0
            else:
                f = x - k
        d_s, d_e = cap[2, k], cap[3, k]
        ds = d_s / grid_step
        dd = d_e / grid_step
        p_const = pp0 + carry_before[i0] * s0 - p_bar
        col_s, col_e = first + j, first + nm + j
        for q in range(nm):
            row = mp_before[i0, q]
            cmat[q, col_s] = (-1.0 if q == j else 0.0) + ds * row
            cmat[q, col_e] = (1.0 if q == j else 0.0) + dd * row
        bounds[col_s] = -((cap[0, k] + f * d_s) + ds * p_const)
        bounds[col_e] = -((cap[1, k] + f * d_e) + dd * p_const)


def qp_setup(sched_pilot, sched_chamber, qp_modes, r, sigma, guarded, pp0, s0, pb0,
             drift, dt, tau_end, chamber, lag, cap_grid, cap, mp, mp_before, carry_gain,
             carry_before, block_start, terminal_outer, terminal_row, move_penalty,
             weights):
    """PilotMpc._qp_problem, compiled: (G, a, C, b) of ``quadprog.solve_qp(G, a, C, b)``
    (C one column per constraint: P no-overshoot, P relay-band, 2 M capacity rows, the
    two slacks >= 0).

    ``chamber`` and ``lag`` as for :func:`simulate_and_score`; ``cap_grid`` = (cells,
    spacing) and ``cap`` the rows of the capacity table; ``weights`` = (eps_os, rho_2 of
    the slacks, rho_1 of the slacks); ``tau_end`` the time constant of the last sample's
    port (the terminal rest pressure, RelayChamberModel.equilibrium).
    """
    P, nm = mp.shape[0], mp.shape[1]
    mb, cb, side, limit = _qp_prediction(sched_chamber, qp_modes, pp0, s0, pb0, drift, dt,
                                         chamber, lag, mp, mp_before, carry_gain,
                                         carry_before)
    cp_last = pp0 + carry_gain[P - 1] * s0
    if qp_modes[P - 1] == _CHARGE:
        t_const = cp_last - chamber[2] + min(drift, 0.0) * tau_end
    else:
        t_const = cp_last + chamber[3] + max(drift, 0.0) * tau_end
    hess, neg_grad = _qp_cost(mb, cb, r, t_const - r[P - 1], terminal_outer, terminal_row,
                              move_penalty, weights[1], weights[2])
    n_rows = 2 * P + 2 * nm + 2
    cmat = np.zeros((nm + 2, n_rows))
    bounds = np.zeros(n_rows)
    _qp_sample_rows(mb, cb, r, sigma, guarded, weights[0], side, limit, mp, pp0, s0,
                    carry_gain, cmat, bounds)
    _qp_capacity_rows(sched_pilot, pp0, s0, cap_grid, cap, mp_before, carry_before,
                      block_start, cmat, bounds)
    cmat[nm, n_rows - 2] = 1.0
    cmat[nm + 1, n_rows - 1] = 1.0
    return hess, neg_grad, cmat, bounds


def warm_up() -> None:
    """Both kernels once on a small problem, with the argument types of the MPC's calls:
    compiled (or loaded from the cache) now. ``python -m
    airbrake_ros.core.control.pilot_mpc_kernels`` (``tools/setup_env.sh``) fills the
    cache."""
    n, nm = 4, 2
    f = np.zeros(n)
    out = [np.zeros(n) for _ in range(3)]
    simulate_and_score(f, 0.0, 0.0, 0.0, 0.0, np.array([0.5, 0.5, 0.5, 0.5, 8.0, 1.0, 2.0]),
                       np.ones((4, 3)), True, np.array([1.0, 2.0, 0.01, 0.01, 0.1, 0.1]),
                       np.ones((12, 3)), f, f, 0.01, 0, True, 0.01, *out,
                       np.zeros(n, dtype=np.int64))
    qp_setup(f, f, np.ones(n, dtype=np.int64), f, f, True, 0.0, 0.0, 0.0, 0.0, 0.01, 0.1,
             np.array([1.0, 2.0, 0.01, 0.01, 0.1, 0.1]), np.ones((12, 3)),
             np.array([2.0, 1.0]), np.ones((4, 3)), np.ones((n, nm)), np.ones((n, nm)),
             f, f, np.zeros(nm, dtype=np.int64), np.eye(nm), np.ones(nm), np.eye(nm),
             np.array([0.01, 1.0, 1.0]))


if __name__ == "__main__":
    import time

    # (the package's module, not __main__: the cache is the one the MPC loads)
    from airbrake_ros.core.control import pilot_mpc_kernels

    start = time.perf_counter()
    compiled = pilot_mpc_kernels.load()
    print(f"pilot_mpc_kernels: {'compiled' if compiled else 'numba missing, Python'} "
          f"in {time.perf_counter() - start:.1f} s")

