"""The pilot-relay MPC's fast paths compute what the model's reference forms compute:
the inlined chamber step, the band coefficients and capacities of the QP set-up, the
transition matrix from cumulative products (doc/mpc.md, section 11.5)."""

import math
import random

import numpy as np
import pytest

from airbrake_ros.core.control.designs import build_pilot_relay
from airbrake_ros.core.control.pilot_mpc import PilotMpc, PilotMpcParameters
from airbrake_ros.core.models.pilot_relay import (
    CHARGE,
    CHARGE_FULL,
    CLOSED,
    EXHAUST,
    EXHAUST_FULL,
)
from airbrake_ros.system.pilot_relay_files import load_pilot_relay


@pytest.fixture(scope="module")
def models():
    valve, relay, _v, _r = load_pilot_relay("plant.yaml", "relay_chamber_identified.yaml")
    return build_pilot_relay(valve, relay)


def _reference_chamber_path(chamber, pp, pb, drift, pilots):
    """The chamber behind a pilot path with RelayChamberModel.step and its mode rule."""
    drift_step = drift * chamber.sample_time_s
    dc, de = chamber.charge_deadband, chamber.exhaust_deadband
    out, modes = [], []
    for pp1 in pilots:
        lead = 0.5 * (pp + pp1) - (pb + drift_step)
        if lead > dc:
            modes.append(CHARGE_FULL if lead >= dc + chamber.charge_band else CHARGE)
            pb = chamber.step(pb, pp, pp1, 1, drift)
        elif lead < -de:
            modes.append(EXHAUST_FULL if lead <= -(de + chamber.exhaust_band) else EXHAUST)
            pb = chamber.step(pb, pp, pp1, 1, drift)
        else:
            modes.append(CLOSED)
            pb += drift_step
        out.append(pb)
        pp = pp1
    return out, modes


def test_the_inlined_chamber_step_is_the_models_step(models):
    stage, chamber = models
    mpc = PilotMpc(stage, chamber, PilotMpcParameters())
    rng = random.Random(3)
    top = stage.supply_gauge_bar
    seen = set()
    for _ in range(200):
        pb = rng.uniform(-0.1, top)
        pp = rng.uniform(0.0, top)
        drift = rng.choice([0.0, rng.uniform(-0.5, 0.5)])
        pilots = []
        p = pp
        for _ in range(mpc.P):
            p = min(max(p + rng.choice([0.0, rng.gauss(0.0, 0.4)]), 0.0), top)
            pilots.append(p)
        fast = mpc._chamber_path(pp, pb, drift, pilots)
        reference = _reference_chamber_path(chamber, pp, pb, drift, pilots)
        assert fast == reference       # the same arithmetic: equal, not close
        seen.update(fast[1])
    # every relay mode was exercised
    assert seen == {CHARGE, CHARGE_FULL, CLOSED, EXHAUST, EXHAUST_FULL}


def test_the_qp_coefficients_and_capacities_are_the_scalar_ones(models):
    stage, chamber = models
    pressures = list(np.linspace(-0.3, chamber.points[-1] + 0.5, 157))
    for charge in (True, False):
        a, c = chamber.band_coefficients(pressures, [charge] * len(pressures))
        mode = CHARGE if charge else EXHAUST
        assert [(x, y) for x, y in zip(a, c)] == [
            chamber.coefficients(p, mode)[:2] for p in pressures]
    for p in np.linspace(-0.2, stage.supply_gauge_bar + 0.2, 97):
        assert stage.capacity_with_slope(p) == stage.capacity(p) + stage.capacity_slope(p)


@pytest.mark.parametrize("low, high, horizon", [(0.3, 0.99, 30), (1e-3, 1e-2, 200)])
def test_the_transition_matrix_is_the_product_of_the_lags(models, low, high, horizon):
    stage, chamber = models
    blocks = [1.0] * (horizon - 10) + [10.0]
    mpc = PilotMpc(stage, chamber, PilotMpcParameters(horizon_samples=horizon,
                                                      move_blocks=blocks))
    rng = np.random.default_rng(5)
    a = rng.uniform(low, high, horizon)
    phi, decay = mpc._transition(a)
    assert np.all(np.isfinite(phi)) and np.all(np.isfinite(decay))
    for i in (0, 1, horizon // 2, horizon - 1):
        assert decay[i] == pytest.approx(math.prod(a[:i + 1]), rel=1e-11, abs=1e-300)
        for j in (0, i // 2, i):
            assert phi[i, j] == pytest.approx(math.prod(a[j + 1:i + 1]), rel=1e-11,
                                              abs=1e-300)
        assert np.all(phi[i, i + 1:] == 0.0)


def test_the_qp_capacity_rows_and_mode_constants_are_the_scalar_ones(models):
    """The QP set-up's inlined capacity look-up is PilotStage.capacity_with_slope's (cell
    rule at both ends of the grid included), and its kept per-mode constants follow the
    dead bands when the MPC learns them."""
    stage, chamber = models
    mpc = PilotMpc(stage, chamber, PilotMpcParameters(rest_learning_rate=0.5))
    mpc._any_guarded = False
    P, nm = mpc.P, mpc.n_moves
    rng = np.random.default_rng(11)
    top = stage.supply_gauge_bar
    for pp0 in (-0.05, 0.0, 1.234, top, top + 0.1):
        sched = list(rng.uniform(-0.2, top + 0.2, P))
        sched[mpc._block_start[1]] = top + 0.05      # past the grid's last cell
        sched[mpc._block_start[2]] = 0.0
        x0 = (pp0, 0.01, 1.0, 0.0)
        zeros = np.zeros(P)
        mb = rng.normal(size=(P, nm))
        side = np.where(rng.random(P) < 0.5, -1.0, 1.0)
        rows, bounds = mpc._qp_constraints(x0, zeros, zeros, sched, side, zeros, mb, zeros,
                                           zeros)
        for j, i0 in enumerate(mpc._block_start):
            p_bar = sched[i0] if j else pp0
            c_s, c_e, d_s, d_e = stage.capacity_with_slope(p_bar)
            offset = pp0 + mpc._carry_before_starts[j] * x0[1] - p_bar
            assert bounds[2 * P + j] == -(c_s + d_s * offset)
            assert bounds[2 * P + nm + j] == -(c_e + d_e * offset)
            assert np.array_equal(rows[2 * P + j, :nm],
                                  -np.eye(nm)[j] + d_s * mpc._block_start_rows[j])
    charge = [bool(v) for v in rng.random(P) < 0.5]
    for dc, de in ((0.02, 0.03), (0.04, 0.03), (0.02, 0.03)):
        mpc.chamber.charge_deadband, mpc.chamber.exhaust_deadband = dc, de
        off, side, limit = mpc._mode_constants(charge, dc, de)
        assert off.tolist() == [dc if up else -de for up in charge]
        assert side.tolist() == [-1.0 if up else 1.0 for up in charge]
        assert limit.tolist() == [chamber.charge_band + dc if up else chamber.exhaust_band + de
                                  for up in charge]
