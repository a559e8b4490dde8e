"""The compiled kernels of the pilot-relay MPC (core/control/pilot_mpc_kernels.py) compute
what its pure-Python methods compute: the candidates' simulation and score bit for bit,
the QP's matrices to rounding, and without numba the module falls back to Python."""

import importlib.util
import logging
import random
import sys

import numpy as np
import pytest

from airbrake_ros.core.control import pilot_mpc_kernels
from airbrake_ros.core.control.designs import build_pilot_relay
from airbrake_ros.core.control.pilot_mpc import PilotMpc, PilotMpcParameters
from airbrake_ros.core.models.pilot_relay import CHARGE, EXHAUST
from airbrake_ros.system.pilot_relay_files import load_pilot_relay

compiled_only = pytest.mark.skipif(not pilot_mpc_kernels.load(), reason="no numba")


@pytest.fixture(scope="module")
def models():
    valve, relay, _v, _r = load_pilot_relay("plant.yaml", "relay_chamber_identified.yaml")
    return build_pilot_relay(valve, relay)


def _random_sample(mpc, rng, top):
    """A state, a reference with its overshoot guard and the MPC's per-sample context."""
    pp, pb = rng.uniform(0.0, top), rng.uniform(-0.1, top)
    x0 = (pp, rng.choice([0.0, rng.uniform(-0.05, 0.05)]), pb,
          rng.choice([0.0, rng.uniform(-0.5, 0.5)]))
    r_list = [rng.uniform(0.0, top)] * mpc.P
    sigma = mpc._overshoot_guard(r_list, pb)
    mpc._any_guarded = any(sigma)
    mpc._smallest_pulses = mpc.pilot.minimum_pulse(pp)
    mpc._last_direction = rng.choice([-1, 0, 1])
    mpc._score_context = (r_list, np.array(r_list), np.array(sigma))
    return x0, r_list, sigma


@compiled_only
def test_the_compiled_simulation_and_score_are_the_python_ones(models):
    stage, chamber = models
    mpc = PilotMpc(stage, chamber, PilotMpcParameters())
    rng = random.Random(11)
    top = stage.supply_gauge_bar
    guarded = 0
    for trial in range(300):
        x0, r, sigma = _random_sample(mpc, rng, top)
        guarded += mpc._any_guarded
        moves = [rng.choice([0.0, rng.gauss(0.0, 0.3), 1e9, -1e9]) for _ in range(mpc.P)]
        mpc.compiled = True
        fast = mpc._simulate(x0, moves, "plan")
        fast_cost = mpc._score(fast, r, sigma)
        mpc.compiled = False
        slow = mpc._simulate(x0, moves, "plan")
        slow_cost = mpc._score(slow, r, sigma)
        # the same arithmetic: equal, not close
        assert (fast.moves, fast.pilot, fast.chamber, fast.modes) == (
            slow.moves, slow.pilot, slow.chamber, slow.modes), trial
        assert fast.score_terms is not None and fast_cost == slow_cost, trial
    assert 0 < guarded < 300      # both branches of the overshoot term were scored


@compiled_only
def test_the_compiled_qp_set_up_is_the_numpy_one(models):
    stage, chamber = models
    mpc = PilotMpc(stage, chamber, PilotMpcParameters())
    rng = random.Random(5)
    top = stage.supply_gauge_bar
    for trial in range(60):
        x0, r, sigma = _random_sample(mpc, rng, top)
        sched_p = [min(max(x0[0] + rng.gauss(0.0, 0.5), 0.0), top) for _ in range(mpc.P)]
        sched_b = [rng.uniform(-0.1, top + 0.2) for _ in range(mpc.P)]
        modes = [rng.choice([CHARGE, EXHAUST]) for _ in range(mpc.P)]
        problems = []
        for compiled in (True, False):
            mpc.compiled = compiled
            problems.append(mpc._qp_problem(x0, np.array(r), np.array(sigma), sched_p,
                                            sched_b, modes))
        for fast, slow in zip(*problems):
            assert fast.shape == slow.shape
            scale = max(1.0, float(np.abs(slow).max()))
            np.testing.assert_allclose(fast, slow, rtol=0.0, atol=1e-12 * scale)


def test_without_numba_the_python_loops_run_and_say_so(monkeypatch, caplog, models):
    monkeypatch.setitem(sys.modules, "numba", None)     # import numba fails
    spec = importlib.util.spec_from_file_location("kernels_without_numba",
                                                  pilot_mpc_kernels.__file__)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    with caplog.at_level(logging.WARNING):
        assert module.load() is False
    module.warm_up()      # (the Python functions)
    assert any("numba is not installed" in rec.getMessage() for rec in caplog.records)
    # the kernels still run (as Python) and give the MPC's plan
    stage, chamber = models
    mpc = PilotMpc(stage, chamber, PilotMpcParameters())
    x0, r, sigma = _random_sample(mpc, random.Random(2), stage.supply_gauge_bar)
    moves = [0.2, -0.1] + [0.0] * (mpc.P - 2)
    mpc.compiled = False
    plan = mpc._simulate(x0, moves, "plan")
    out = [np.empty(mpc.P) for _ in range(3)]
    modes = np.empty(mpc.P, dtype=np.int64)
    module.simulate_and_score(
        np.array(moves), x0[0], x0[1], x0[2], x0[3] * chamber.sample_time_s,
        mpc._kernel_stage, mpc._kernel_cap, mpc._capacities_nonnegative,
        mpc._kernel_chamber(), mpc._kernel_lag, np.array(r), np.array(sigma), 0.0, 0,
        False, 0.0, *out, modes)
    assert [v.tolist() for v in out] == [plan.moves, plan.pilot, plan.chamber]
    assert modes.tolist() == plan.modes
