"""The command delay in the pilot-relay model, estimator and MPC (doc/mpc.md, section 12):
on the CAN path a command acts d after its sample, the previous one until then."""

import pytest

from airbrake_ros.core.can.path_model import CanPathModel
from airbrake_ros.core.closed_loop import simulate
from airbrake_ros.core.control.designs import GainScheduleSettings, build_pilot_relay
from airbrake_ros.core.control.pilot_kalman import (
    PilotEstimate,
    PilotKalmanParameters,
    PilotRelayEstimator,
)
from airbrake_ros.core.control.pilot_mpc import PilotMpc, PilotMpcParameters, PilotRelayController
from airbrake_ros.core.parameters import ParameterError
from airbrake_ros.core.plant import ValvePlant
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.system.pilot_relay_files import load_pilot_relay

DELAY_S = 0.002   # the CAN path's median, on the emulator's 1 ms grid
STEP_S = 0.001    # the plant's integration step
T_S = 0.01


@pytest.fixture(scope="module")
def valve_and_models():
    valve, relay, _v, _r = load_pilot_relay("plant.yaml", "relay_chamber_identified.yaml")
    return valve, build_pilot_relay(valve, relay)


def _run_delayed(plant: ValvePlant, previous, duties, delay_steps: int) -> None:
    """One sample of the plant whose new duties arrive ``delay_steps`` ms late."""
    for i in range(round(T_S / STEP_S)):
        plant.step(*(previous if i < delay_steps else duties))


# a charge at full duty, a half-duty sample, a rest, a vent at full duty, a rest
_COMMANDS = [(1.0, 0.0)] * 3 + [(0.5, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 1.0),
                                (0.0, 1.0), (0.0, 0.0), (0.0, 0.0)]


def _plant_at(valve, gauge_bar: float) -> ValvePlant:
    plant = ValvePlant(valve, dt_s=STEP_S)
    plant.reset(chamber_pressure_pa=valve.atmospheric_pressure_pa + gauge_bar * PA_PER_BAR)
    return plant


def test_the_pilot_integration_split_at_the_delay_is_the_plants_with_a_late_command(
        valve_and_models):
    valve, (stage, _chamber) = valve_and_models
    plant = _plant_at(valve, 1.0)
    pp0 = plant.pilot_pressure_gauge_pa / PA_PER_BAR
    aware = unaware = (pp0, 0.0, 0.0)
    previous = (0.0, 0.0)
    worst_aware = worst_unaware = 0.0
    for duties in _COMMANDS:
        _run_delayed(plant, previous, duties, round(DELAY_S / STEP_S))
        aware = stage.advance_delayed(*aware, previous, duties, DELAY_S)
        unaware = stage.advance(*unaware, *duties)
        truth = plant.pilot_pressure_gauge_pa / PA_PER_BAR
        worst_aware = max(worst_aware, abs(aware[0] - truth))
        worst_unaware = max(worst_unaware, abs(unaware[0] - truth))
        previous = duties
    # the model is the plant's own pilot physics: with the delay it is the plant to
    # rounding; without it, every change of the duties is 2 ms of full flow off
    assert worst_aware < 2e-3
    assert worst_unaware > 0.05
    # d = 0 is the undelayed sample exactly (the lockstep twin stays sample-exact)
    assert stage.advance_delayed(pp0, 0.3, 0.0, (1.0, 0.0), (0.2, 0.0), 0.0) == \
        stage.advance(pp0, 0.3, 0.0, 0.2, 0.0)


def _pilot_error(valve, stage, chamber, delay_model_s: float) -> float:
    """Worst pilot estimate error of the filter over the command sequence on the plant
    with commands 2 ms late."""
    plant = _plant_at(valve, 1.0)
    estimator = PilotRelayEstimator(stage, chamber, PilotKalmanParameters(),
                                    command_delay_s=delay_model_s)
    estimator.reset(plant.chamber_pressure_gauge_pa / PA_PER_BAR)
    previous = (0.0, 0.0)
    worst = 0.0
    for duties in _COMMANDS:
        estimator.correct(plant.chamber_pressure_gauge_pa / PA_PER_BAR)
        estimator.predict(*duties)
        _run_delayed(plant, previous, duties, round(DELAY_S / STEP_S))
        worst = max(worst, abs(estimator.pilot_bar - plant.pilot_pressure_gauge_pa / PA_PER_BAR))
        previous = duties
    return worst


def test_the_estimator_that_knows_the_delay_tracks_the_pilot_of_the_delayed_valve(
        valve_and_models):
    valve, (stage, chamber) = valve_and_models
    aware = _pilot_error(valve, stage, chamber, DELAY_S)
    unaware = _pilot_error(valve, stage, chamber, 0.0)
    assert aware < 0.01
    assert unaware > 5 * aware


def test_the_mpc_plans_from_the_state_at_which_its_command_acts(valve_and_models):
    _valve, (stage, chamber) = valve_and_models
    est = PilotEstimate(2.0, 1.8, 0.0, 1.0, 0.0, 1.8, 0.0)   # supply solenoid open
    mpc = PilotMpc(stage, chamber, PilotMpcParameters(), command_delay_s=DELAY_S)
    mpc.set_applied_command(1.0)                 # the previous command: full charge
    pp, a_s, a_e, pb = mpc.state_at_command(est)
    expected = stage.advance_for(2.0, 1.0, 0.0, 1.0, 0.0, DELAY_S)
    assert (pp, a_s, a_e) == pytest.approx(expected)
    # 2 ms of full flow: a fifth of the sample's capacity, and the chamber follows
    assert pp - 2.0 == pytest.approx(0.2 * stage.capacity(2.0)[0], rel=0.05)
    assert 1.8 < pb < 1.8 + 0.1
    # nothing acting: the state of the sample; d = 0: always the state of the sample
    mpc.set_applied_command(0.0)
    rest = PilotEstimate(2.0, 1.98, 0.0, 0.0, 0.0, 1.98, 0.0)
    assert mpc.state_at_command(rest) == (2.0, 0.0, 0.0, 1.98)
    undelayed = PilotMpc(stage, chamber, PilotMpcParameters())
    undelayed.set_applied_command(1.0)
    assert undelayed.state_at_command(est) == (2.0, 1.0, 0.0, 1.8)


def test_the_timing_spread_widens_the_pilots_uncertainty_only_when_the_duties_change(
        valve_and_models):
    _valve, (stage, chamber) = valve_and_models
    spread = 0.001
    est = PilotRelayEstimator(stage, chamber,
                              PilotKalmanParameters(command_delay_noise_s=spread),
                              command_delay_s=DELAY_S)
    est.reset(1.0)
    p00 = est.covariance[0, 0]
    est.predict(1.0, 0.0)     # the supply opens: the pilot's rate jumps by its capacity
    grown = est.covariance[0, 0] - p00
    rate = stage.capacity(1.0)[0] / T_S
    w_p = PilotKalmanParameters().pilot_process_noise_bar2
    assert grown == pytest.approx(w_p + (rate * spread) ** 2, rel=1e-6)
    before = est.covariance[0, 0]
    est.predict(1.0, 0.0)     # the same duties: only the pilot's own process noise
    assert est.covariance[0, 0] - before == pytest.approx(w_p, rel=1e-6)


@pytest.mark.parametrize("delay", [-0.001, 0.011])
def test_a_command_delay_beyond_one_sample_is_refused(valve_and_models, delay):
    _valve, (stage, chamber) = valve_and_models
    with pytest.raises(ValueError, match="within one sample"):
        PilotMpc(stage, chamber, PilotMpcParameters(), command_delay_s=delay)
    with pytest.raises(ValueError, match="within one sample"):
        PilotRelayEstimator(stage, chamber, command_delay_s=delay)
    with pytest.raises(ParameterError, match="command_delay_s"):
        GainScheduleSettings(command_delay_s=delay)


#: (start s, bar): a charge from 0 to 1 bar at full duty, then 0.1 bar stairs
_STAIRS = ((0.0, 0.0), (0.2, 1.0), (1.0, 1.1), (1.5, 1.2), (2.0, 1.3), (2.5, 1.3))


def _staircase(t: float) -> float:
    return max(v for t0, v in _STAIRS[:-1] if t >= t0 - 1e-9) * PA_PER_BAR if t >= 0.2 - 1e-9 \
        else 0.0


def _hold_error(valve, stage, chamber, delay_s: float, spread_s: float, seed: int = 1
                ) -> float:
    controller = PilotRelayController(
        PilotRelayEstimator(stage, chamber, PilotKalmanParameters(
            chamber_process_noise_bar2=1e-3, command_delay_noise_s=spread_s),
            command_delay_s=delay_s),
        PilotMpc(stage, chamber, PilotMpcParameters(terminal_weight=60.0),
                 command_delay_s=delay_s))
    path = CanPathModel(pressure_resolution_pa=0.0, reference_phase=False, seed=seed)
    duration = _STAIRS[-1][0]
    rec = simulate(valve, lambda t, r, y: controller.make_step(y / PA_PER_BAR, r / PA_PER_BAR,
                                                               [r / PA_PER_BAR] * 30),
                   _staircase, duration, initial_gauge_pa=1.0 * PA_PER_BAR,
                   **path.simulate_options(duration))
    # the last 0.2 s of every hold of the stairs, where the chamber has settled
    ends = [t0 for t0, _v in _STAIRS[2:]]
    errors = [abs(r - y) / PA_PER_BAR for t, r, y in zip(rec.t_s, rec.reference_pa,
                                                         rec.pressure_pa)
              if any(end - 0.2 <= t < end for end in ends)]
    return sum(errors) / len(errors)


def test_on_the_can_path_the_holds_of_the_delay_aware_controller_rest_at_the_reference(
        valve_and_models):
    valve, (stage, chamber) = valve_and_models
    # over four draws of the latency: one draw can leave the delay-free controller's
    # pilot estimate right after the charge by luck, as the median delay alone does
    # (seed 4 before the travel-matched relay step of doc/mpc.md 12.8, seed 1 after it:
    # 0.010 and 0.006 bar); the suite's figures: doc/mpc.md, section 12
    seeds = (1, 2, 3, 4)
    aware = [_hold_error(valve, stage, chamber, DELAY_S, 0.0009, seed) for seed in seeds]
    unaware = [_hold_error(valve, stage, chamber, 0.0, 0.0, seed) for seed in seeds]
    assert max(aware) < 0.02                      # measured 0.005-0.014 bar
    # measured: the means 0.0087 and 0.032 bar (0.0087 and 0.048 before 12.8)
    assert sum(unaware) > 3 * sum(aware)
