"""The MPC of the pilot-relay model, scheduled along its prediction (sections 4.1, 4.3).

What the paper's MPC (Eq. 6-15, :mod:`airbrake_ros.core.control.mpc`) becomes on the
pilot-relay model (:mod:`airbrake_ros.core.models.pilot_relay`), measured step by step
on the envelope suite (``doc/mpc.md``, section 11).

Decision variables
------------------
The moves are pilot increments :math:`w(k+i)` (bar): the whole pilot change the command
of sample k+i makes. The valve command follows from the first move through the
first-principles pilot stage, :math:`u = \\pm\\,\\mathrm{duty}(p_p, w)`
(:meth:`PilotStage.duty_for_increment`), so the orifice law and the PWM rule are
inverted exactly instead of being linearised. As in Eq. 11 the moves are blocked
(``move_blocks``: a move is held over a block of samples).

Prediction (Eq. 12-14 with a time-varying model)
------------------------------------------------
Pilot, with the solenoid lag (``carry`` :math:`\\varphi`, ``carry_decay`` :math:`\\epsilon`
of the pilot stage, :math:`s` the openings in bar per sample):

.. math::

    p_p(i+1) = p_p(i) + (1 - \\varphi) w(i) + \\varphi s(i), \\qquad
    s(i+1) = \\epsilon s(i) + (1 - \\epsilon) w(i),

so :math:`p_p(i+1) = p_p(0) + \\varphi s(0) \\frac{1 - \\epsilon^{i+1}}{1 - \\epsilon}
+ \\sum_{j \\le i} (1 - \\varphi \\epsilon^{i-j}) w(j)` (a constant matrix). Chamber: the
relay-chamber lag in the mode m(i) (charge, exhaust, closed) of the sample,

.. math::

    p_b(i+1) = a_i p_b(i) + (1 - a_i)(p_p(i) - o_i) + c_i (p_p(i+1) - p_p(i)),

:math:`(a_i, c_i, o_i)` from :meth:`RelayChamberModel.coefficients` at the scheduled
chamber pressure :math:`\\bar p_b(i)`: **the model is scheduled on the predicted pressure
sample by sample**, the generalisation of the paper's switching by the reference (section
4.3), with design points from the vented chamber to near supply instead of three. The
schedule :math:`(\\bar p_p, \\bar p_b, m)` is the nonlinear prediction of the previous
sample's plan, shifted by one sample; after a first solution the model is re-scheduled
on its own prediction once (``relinearize``).

Cost (Eq. 8) and constraints
----------------------------
.. math::

    J = \\sum_{i=1}^{P} (p_b(i) - r(k+i))^2 + \\rho \\sum_i w(i)^2
        + q_T (p_b^\\infty - r(k+P))^2 + \\lambda\\,[\\text{a solenoid opens}]
        + \\rho_1 s + \\rho_2 s^2,

:math:`p_b^\\infty` the chamber's rest pressure for the pilot at the end of the horizon
(:meth:`RelayChamberModel.equilibrium`), R(k+1) of Eq. 9 the reference preview. Soft
constraints (one slack each): no overshoot, :math:`\\sigma_i (p_b(i) - r(k+i)) \\le
\\epsilon_{os}` where the reference is more than ``overshoot_guard_bar`` away from the
measured side (:math:`\\sigma_i` its sign); the relay in its proportional band,
:math:`p_p - p_b \\le B_c + \\delta_c` (charge), :math:`p_b - p_p \\le B_e + \\delta_e`
(exhaust), where the linear model holds. Hard: each move within what the solenoid can
do from the predicted pilot pressure, :math:`-C_e(p_p) \\le w \\le C_s(p_p)`
(:meth:`PilotStage.capacity`, linearised at the schedule). Solved exactly by the dual
active-set method (``quadprog``).

The PWM dead band and the choice among plans
--------------------------------------------
A command inside the dead band moves no air, so the first move is either 0 or at least
the smallest pulse (:meth:`PilotStage.minimum_pulse`): a non-convex set. Every candidate
plan is therefore simulated on the nonlinear model (pilot stage, relay dead band and
saturation) and scored with J; a plan whose first move is below the smallest pulse is
scored with its first move at 0 and at the smallest pulse. The candidates: the QP plan
on the previous schedule, the QP plan with every mode in the direction of the reference
(after a jump the old schedule is wrong), "do nothing" and "land": the pilot moved at
once to where the chamber comes to rest at the reference (:math:`r + \\delta_c` from
below, :math:`r - \\delta_e` from above). At a hold with the relay closed only the last
two are scored (no QP): a hold is the pilot at the right pressure with both solenoids
closed, and :math:`\\lambda` keeps the valve quiet unless a correction pays for its
switching.

Reference preview
-----------------
``step`` takes the reference at the sample and its preview r(k+1), ..., r(k+N)
(Eq. 9; shorter previews are extended with their last value). The end of a hold is seen
only ``hold_end_preview_samples`` ahead (all of it with ``anticipate_hold_end``): while
the reference has been constant, the preview is held at the hold value unless the hold
ends within that many samples, so that the hold is kept as scripted and the solenoids do
not switch in it. One sample (the shipped value) opens the solenoid in the hold's last
sample, when the chamber cannot move yet (the solenoid's and the relay's lag); ramps and
modulations are previewed over the whole horizon.

Command delay
-------------
On the CAN path a command reaches the valve d after the sample it answers
(``command_delay_s``: the path's median sample-to-command latency, about 2 ms of the
10 ms period); until then the previous command still acts. The plan therefore starts
where the valve will be when its first command takes effect: the estimate of the sample
advanced over d with the previous command's duties (:meth:`PilotMpc.state_at_command`:
the pilot stage's own integration, the relay-chamber lag over d), and predicts from
there on the grid t_k + d + iT, on which every later command acts for a whole period
(the estimator's time update splits the pilot's integration at d the same way). d = 0,
the lockstep bench, is the plan from the sample itself.

Offset-free holds
-----------------
A chamber at rest farther from the pilot than the relay's modelled dead band (the gas
cooling after a fast charge, a relay inlet barely open) leaves a hold offset the model
does not predict. With ``rest_learning_rate`` > 0 the MPC keeps its own copy of the
relay model and widens that copy's dead band towards the lead of such rests (never
narrows it): the landings that follow put the pilot where the chamber really rests.
The estimator keeps the identified model.

The chamber's speed and the command's timing
--------------------------------------------
With ``speed_learning_prior_bar`` > 0 the MPC's copy also learns the chamber's charge
speed: in the samples the relay's inlet is fully open the chamber's travel does not
depend on the pilot, so the estimate's travel over the table's prediction of it is the
speed against the table's (a chamber of another volume fills faster or slower by one
factor at every pressure); once it is more than ``speed_tolerance`` from 1 the model's
charge time constants are divided by it (:meth:`RelayChamberModel.with_speed`). With a
spread sigma_d of the command delay (the CAN path; ``command_delay_noise_s``) every change
of the pilot's rate an approach's plan makes may leave a pilot error of sigma_d times the
jump, which the saturated relay does not show: the score and the QP charge
``timing_weight`` (sigma_d / T)^2 (w_i - w_(i-1))^2 for it (``doc/mpc.md`` 12.9).

The solenoids' flow gains
-------------------------
With ``flow_gain_prior_bar`` > 0 the MPC's pilot stage takes the solenoids' air per duty
that the estimate's pilot shows: over the samples of a pulse started with the relay out
of its band, the estimate's pilot change over the valve file's stage's for the applied
duties (the estimator learns the gains from the chamber, ``FlowGainLearner``); once it
is more than ``planned_flow_gain_tolerance`` from 1 the stage's orifices are scaled by it
(:meth:`PilotStage.with_flow_gains`, ``doc/mpc.md`` 12.10).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from airbrake_ros.core.control import pilot_mpc_kernels as kernels
from airbrake_ros.core.control.pilot_kalman import PilotEstimate, PilotRelayEstimator
from airbrake_ros.core.models.pilot_relay import (
    CHARGE,
    CHARGE_FULL,
    CLOSED,
    EXHAUST,
    EXHAUST_FULL,
    PilotStage,
    RelayChamberModel,
)
from airbrake_ros.core.parameters import ParameterError, ParameterSet, param
from airbrake_ros.core.pwm import DEFAULT_DEADBAND, duties_from_u

__all__ = ["PilotMpcParameters", "PilotMpcResult", "PilotMpc", "PilotRelayController"]

#: A landing does not chase a pilot error below this (bar): a tenth of the smallest pulse.
_LANDING_TOLERANCE_BAR = 0.002
#: The resolution of the chamber speed the MPC's model is switched to (speed learning).
_SPEED_STEP = 0.02
#: The resolution of the solenoids' flow gains the MPC's pilot model is switched to.
_FLOW_GAIN_STEP = 0.02
#: A sample counts for the flow gains when the valve file's pilot stage moves the pilot
#: by at least this (bar): a pulse, not the tail of a closing solenoid.
_FLOW_GAIN_MIN_CHANGE_BAR = 0.02


@dataclass(frozen=True)
class PilotMpcParameters(ParameterSet):
    """Horizon, weights and constraints of the pilot-relay MPC (module docstring)."""

    horizon_samples: int = param(30, "P: samples predicted (the prediction horizon of "
                                 "Eq. 8-14)", low=2, high=500)
    move_blocks: list = param(
        [1.0, 1.0, 1.0, 2.0, 3.0, 4.0, 6.0, 12.0], "samples each move of the control "
        "horizon is held (M = len, the sum = P)")
    move_weight_per_bar2: float = param(
        1e-4, "rho: weight of a pilot increment (per bar^2, against bar^2 of error)",
        low=0.0, low_open=True)
    terminal_weight: float = param(
        30.0, "q_T: weight of the chamber's rest pressure after the horizon (the samples "
        "of error it stands for)", low=0.0)
    switching_cost: float = param(
        0.02, "lambda: cost of every opening of a solenoid a plan makes (bar^2 of error "
        "over the horizon)", low=0.0)
    overshoot_allowance_bar: float = param(
        0.01, "eps_os: how far the prediction may pass the reference", low=0.0, high=1.0)
    overshoot_guard_bar: float = param(
        0.05, "the no-overshoot constraint applies where the reference is at least this "
        "far from the estimated chamber pressure", low=0.0, high=10.0)
    slack_linear_weight: float = param(100.0, "rho_1 of the slacks (per bar)", low=0.0)
    slack_quadratic_weight: float = param(1.0e4, "rho_2 of the slacks (per bar^2)",
                                          low=0.0, low_open=True)
    relinearize: int = param(
        1, "how often at most the model is re-scheduled on a solution's prediction and "
        "solved again (while its relay modes differ from the schedule's)", low=0, high=10)
    hold_band_bar: float = param(
        0.1, "at a hold, with the chamber and its rest pressure within this of the "
        "reference and no solenoid open, only 'do nothing' and 'land' are scored (no QP)",
        low=0.0, high=10.0)
    anticipate_hold_end: bool = param(
        False, "preview the end of a hold over the whole horizon (start moving as early "
        "as the cost asks, before the reference does)")
    rest_learning_rate: float = param(
        0.0, "offset-free holds: the share by which a rest of the chamber outside the "
        "modelled relay dead band widens the MPC's dead band (its landing goal and "
        "prediction) towards the rest's lead; 0: the identified band", low=0.0, high=1.0)
    rest_learning_after_samples: int = param(
        20, "a rest counts once the reference has held this long and the solenoids "
        "are closed", low=1, high=1000)
    rest_deadband_limit_bar: float = param(
        0.06, "the learnt dead band is kept below this", low=0.0, high=1.0)
    hold_end_preview_samples: int = param(
        0, "show the end of a hold this many samples before it comes (the solenoid and "
        "relay lag: the chamber does not move yet); 0: not before the reference moves",
        low=0, high=500)
    speed_learning_prior_bar: float = param(
        0.0, "the chamber's charge speed estimated from the samples the relay's inlet is "
        "fully open in (doc/mpc.md 12.9): the predicted travel (bar) for which the "
        "identified table's speed counts against the measured travel; 0: the table's "
        "speed",
        low=0.0, high=100.0)
    speed_factor_limit: float = param(
        1.5, "the estimated speed stays within 1/limit and limit times the table's",
        low=1.0, high=4.0)
    timing_weight: float = param(
        100.0, "with a spread of the command delay (the estimator's command_delay_noise_s "
        "sigma_d): every change of the pilot's rate an approach's plan makes may leave a "
        "pilot error of sigma_d times the rate's jump, which the chamber does not show "
        "while the relay is saturated; its variance counts as this many samples of error "
        "(doc/mpc.md 12.9)", low=0.0)
    speed_tolerance: float = param(
        0.05, "the MPC keeps the table's speed while the estimated one is within this "
        "share of it (the table's accuracy on the plant it was identified on)",
        low=0.0, high=1.0)

    flow_gain_prior_bar: float = param(
        0.0, "the solenoids' flow gains (air per duty against the valve file's, supply "
        "and exhaust apart) the MPC plans with, measured as the estimate's pilot change "
        "over the valve file's pilot stage's for the applied duties in the samples of a "
        "pulse (doc/mpc.md 12.10): the pilot change (bar) for which the file's gain "
        "counts; 0: the file's gains", low=0.0, high=100.0)
    planned_flow_gain_tolerance: float = param(
        0.05, "the MPC keeps the file's flow gain while the measured one is within this "
        "share of it", low=0.0, high=1.0)

    def validate(self) -> None:
        blocks = self.move_blocks
        if not blocks or any(b != int(b) or b < 1 for b in blocks):
            raise ParameterError("move_blocks", "needs positive whole numbers")
        if int(sum(blocks)) != self.horizon_samples:
            raise ParameterError("move_blocks", f"must sum to the prediction horizon "
                                 f"P = {self.horizon_samples}, got {int(sum(blocks))}")


@dataclass(frozen=True, slots=True)
class PilotMpcResult:
    """One sample: the command, the chosen plan and what it cost to find."""

    u: float
    increment_bar: float          # the first move, w(k)
    candidate: str                # which plan was chosen
    cost: float
    predicted_pilot_bar: np.ndarray
    predicted_chamber_bar: np.ndarray
    qp_solves: int
    compute_time_s: float


@dataclass
class _Plan:
    name: str
    moves: list                   # w(k+i), i = 0..P-1
    pilot: list                   # p_p(k+1..k+P)
    chamber: list                 # p_b(k+1..k+P)
    modes: list                   # relay mode of each sample
    cost: float = math.inf
    #: the score's sums from the compiled simulation (tracking, moves, worst overshoot,
    #: openings) against the reference of ``PilotMpc._score_context``
    score_terms: tuple | None = None


class PilotMpc:
    """The gain-scheduled MPC on the pilot-relay model (module docstring)."""

    def __init__(self, pilot: PilotStage, chamber: RelayChamberModel,
                 params: PilotMpcParameters | None = None, *,
                 command_delay_s: float = 0.0, command_delay_noise_s: float = 0.0):
        self.pilot = pilot
        #: the pilot stage of the valve file (``pilot`` may be it at learnt flow gains)
        self._nominal_pilot = pilot
        #: the solenoids' flow gains of the MPC's pilot model (``flow_gain_prior_bar``)
        self.flow_gains = (1.0, 1.0)
        self.params = params if params is not None else PilotMpcParameters()
        prm = self.params
        pilot.delay_substeps(command_delay_s)   # ValueError beyond one sample
        #: d: the command of a sample acts from d after it (section "Command delay")
        self.command_delay_s = float(command_delay_s)
        if not 0.0 <= command_delay_noise_s <= pilot.sample_time_s:
            raise ValueError(f"command delay spread {command_delay_noise_s!r} s is not "
                             "within one sample")
        #: sigma_d: the spread of that delay (the timing cost, ``timing_weight``)
        self.command_delay_noise_s = float(command_delay_noise_s)
        # the MPC's own view of the relay (its dead band is learnt at rests, its speed
        # while a port is fully open; the estimator keeps the identified one)
        learning = prm.rest_learning_rate > 0.0 or prm.speed_learning_prior_bar > 0.0
        self.chamber = copy.copy(chamber) if learning else chamber
        self._identified_chamber = chamber
        self._identified_deadbands = (chamber.charge_deadband, chamber.exhaust_deadband)
        #: the charge speed of the MPC's chamber model against the table's, and the
        #: models of the speeds met so far (switching back to one costs nothing)
        self.speed = 1.0
        self._speed_models: dict[float, tuple] = {}
        if prm.speed_learning_prior_bar > 0.0:
            chamber.with_speed(1.0, 1.0)   # the travel tables, built now
        self.P = prm.horizon_samples
        self.blocks = [int(b) for b in prm.move_blocks]
        self.n_moves = len(self.blocks)
        self._block_of = [j for j, b in enumerate(self.blocks) for _ in range(b)]
        self._block_start = [sum(self.blocks[:j]) for j in range(self.n_moves)]
        lengths = np.array(self.blocks, dtype=float)
        phi, eps = pilot.carry, pilot.carry_decay
        P = self.P
        i = np.arange(P)
        lag = np.tril(1.0 - phi * eps ** np.subtract.outer(i, i).clip(min=0))
        blocking = np.zeros((P, self.n_moves))
        blocking[i, self._block_of] = 1.0
        #: p_p(i+1) = pp0 + carry_gain[i] s0 + pilot_matrix[i] U
        self._pilot_matrix = lag @ blocking
        self._pilot_before = np.vstack([np.zeros(self.n_moves), self._pilot_matrix[:-1]])
        self._carry_gain = phi * (1.0 - eps ** (i + 1)) / (1.0 - eps)
        self._carry_before = np.r_[0.0, self._carry_gain[:-1]]
        self._move_penalty = 2.0 * prm.move_weight_per_bar2 * np.diag(lengths)
        # what the QP's set-up needs of the parameters alone, built once (section 11.5 of
        # doc/mpc.md: the set-up is most of a QP plan's time)
        nm = self.n_moves
        t_row = self._pilot_matrix[-1]
        self._terminal_outer = prm.terminal_weight * np.outer(t_row, t_row)
        self._terminal_row = prm.terminal_weight * t_row
        self._block_of_index = np.array(self._block_of)
        self._block_start_rows = self._pilot_before[self._block_start]
        self._carry_before_starts = self._carry_before[self._block_start]
        self._tril_mask = np.tri(P, dtype=bool)
        self._tril_float = np.tri(P)
        # the QP's matrices with their constant entries: the slacks' weights, the
        # regularisation, the slack columns of the constraint rows (C z >= b row-wise:
        # P no-overshoot rows, P relay-band rows, 2 M capacity rows, the 2 slacks >= 0)
        self._move_penalty = self._move_penalty + 1e-10 * np.eye(nm)
        self._hessian_template = np.zeros((nm + 2, nm + 2))
        self._hessian_template[nm, nm] = self._hessian_template[nm + 1, nm + 1] = (
            2.0 * prm.slack_quadratic_weight)
        self._gradient_template = np.zeros(nm + 2)
        self._gradient_template[nm:] = prm.slack_linear_weight
        self._rows_template = np.zeros((2 * P + 2 * nm + 2, nm + 2))
        self._rows_template[:P, nm] = 1.0
        self._rows_template[P:2 * P, nm + 1] = 1.0
        self._rows_template[-2, nm] = self._rows_template[-1, nm + 1] = 1.0
        self._bounds_template = np.zeros(2 * P + 2 * nm + 2)
        self._bounds_template[:P] = -prm.overshoot_allowance_bar
        self._capacity_eye = np.vstack([-np.eye(nm), np.eye(nm)])
        self._capacity_rows = np.vstack([self._block_start_rows, self._block_start_rows])
        # the look-up tables of the hot loops, built now rather than in the first sample,
        # with each cell's step to the next grid point (the interpolations' differences)
        _inv, _cells, *lag_columns = chamber.lag_table(1)
        self._lag_steps = tuple([b - a for a, b in zip(col, col[1:])] for col in lag_columns)
        self._pilot_constants_of: tuple | None = None
        self._mode_constants_of: dict[tuple, tuple] = {}
        _inv, cap_cells, cap_s, cap_e = pilot.capacity_table()
        # each cell's step to the next grid point (the interpolations' differences)
        self._capacity_steps = ([b - a for a, b in zip(cap_s, cap_s[1:])],
                                [b - a for a, b in zip(cap_e, cap_e[1:])])
        # PilotStage.capacity_with_slope's grid (the stage's own spacing), for the QP
        self._capacity_grid = (cap_cells, pilot.supply_gauge_bar / cap_cells, cap_s, cap_e)
        self._capacities_nonnegative = min(cap_s) >= 0.0 and min(cap_e) >= 0.0
        # the timing cost (the delay's spread): gain * sum of the squared changes of
        # the moves, from the applied one; in the QP over the blocked moves
        self._timing_gain = prm.timing_weight * (
            self.command_delay_noise_s / pilot.sample_time_s) ** 2
        differences = np.eye(nm) - np.eye(nm, k=-1)     # z_j - z_(j-1), z_(-1) applied
        self._timing_hessian = np.zeros((nm + 2, nm + 2))
        self._timing_hessian[:nm, :nm] = 2.0 * self._timing_gain * (
            differences.T @ differences)
        self._build_kernel_tables()
        self.reset()

    def _build_kernel_tables(self) -> None:
        """The tables of the compiled kernels (:mod:`pilot_mpc_kernels`) as arrays;
        ``compiled`` false: the pure-Python methods (the same results)."""
        #: the hot loops run compiled (numba there); the tests set it false to compare
        self.compiled = kernels.load()
        stage = self.pilot
        inv, cells, cap_s, cap_e = stage.capacity_table()
        step_s, step_e = self._capacity_steps
        phi, eps = stage.carry, stage.carry_decay
        self._kernel_stage = np.array([1.0 - phi, phi, eps, 1.0 - eps,
                                       stage.supply_gauge_bar, inv, cells])
        self._kernel_cap = np.array([cap_s, cap_e, step_s + [0.0], step_e + [0.0]])
        self._kernel_cap_grid = np.array(self._capacity_grid[:2], dtype=float)
        _inv, _cells, *lag_columns = self.chamber.lag_table(1)
        self._kernel_lag = np.array(list(lag_columns)
                                    + [steps + [0.0] for steps in self._lag_steps])
        self._kernel_block_start = np.array(self._block_start, dtype=np.int64)
        prm = self.params
        self._kernel_weights = np.array([prm.overshoot_allowance_bar,
                                         prm.slack_quadratic_weight,
                                         prm.slack_linear_weight])
        self._kernel_chamber_of: tuple = (None, None)
        self._score_context: tuple | None = None

    def _kernel_chamber(self) -> np.ndarray:
        """(1/spacing, cells, delta_c, delta_e, B_c, B_e) of the MPC's relay model for the
        kernels (the dead bands may be learnt: rebuilt when they change)."""
        chamber = self.chamber
        key = (chamber.charge_deadband, chamber.exhaust_deadband)
        cached_key, cached = self._kernel_chamber_of
        if cached_key != key:
            inv, cells, *_columns = chamber.lag_table(1)
            cached = np.array([inv, cells, key[0], key[1], chamber.charge_band,
                               chamber.exhaust_band])
            self._kernel_chamber_of = (key, cached)
        return cached

    # ------------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the previous plan and the reference history."""
        self._plan: _Plan | None = None
        self._last_direction = 0
        self._reference_history: list[float] = []
        self._drift = 0.0
        self._expected_reference: list[float] | None = None
        self._guarded: tuple = (None, 0.0)
        self._any_guarded = False      # this sample's overshoot guard is on somewhere
        self._held_samples = 0
        self._last_chamber: float | None = None
        self._applied_duties = (0.0, 0.0)   # the command acting until d into the sample
        self._applied_move = 0.0            # the pilot increment of that command
        prior = self.params.speed_learning_prior_bar
        #: travel (bar) measured and predicted by the table in the samples of the charges
        #: the inlet was fully open in, with the prior's weight at the table's speed
        self._speed_evidence = [prior, prior]
        self._speed_previous: tuple | None = None
        if self.speed != 1.0:
            self._apply_speed(1.0)
        gain_prior = self.params.flow_gain_prior_bar
        #: (measured, modelled) pilot change of the pulses, supply and exhaust
        self._gain_evidence = [[gain_prior, gain_prior], [gain_prior, gain_prior]]
        self._gain_previous: tuple | None = None
        if self.flow_gains != (1.0, 1.0):
            self._apply_flow_gains((1.0, 1.0))
        self.chamber.charge_deadband, self.chamber.exhaust_deadband = (
            self._identified_deadbands)

    def set_applied_command(self, u: float) -> None:
        """Someone else (a safe command) decided this sample: forget the plan."""
        self._plan = None
        self._last_direction = 0 if u == 0.0 else (1 if u > 0.0 else -1)
        self._applied_duties = duties_from_u(u, self.pilot.pwm_deadband)
        self._applied_move = 0.0

    def state_at_command(self, estimate) -> tuple[float, float, float, float]:
        """(p_p, a_s, a_e, p_b) when this sample's command takes effect: the estimate of
        the sample advanced over the command delay d with the previous command's duties
        (the pilot stage's own integration, the relay-chamber lag over d); with d = 0 the
        estimate itself."""
        pp, pb = float(estimate.pilot_bar), float(estimate.chamber_bar)
        a_s, a_e = float(estimate.supply_opening), float(estimate.exhaust_opening)
        d = self.command_delay_s
        if d <= 0.0:
            return pp, a_s, a_e, pb
        ds, de = self._applied_duties
        pp_d, a_s, a_e = self.pilot.advance_for(pp, a_s, a_e, ds, de, d)
        pb = self.chamber.advance(pb, pp, pp_d, d, float(estimate.drift_bar_per_s))
        return pp_d, a_s, a_e, pb

    # -------------------------------------------------------------------- reference
    def horizon_reference(self, reference_now: float, preview: Sequence[float]) -> list[float]:
        """r(k+1..k+P): the preview extended with its last value, held at the hold value
        until the hold ends unless ``anticipate_hold_end`` (module docstring)."""
        P = self.P
        r = [float(v) for v in preview[:P]]
        last = r[-1] if r else float(reference_now)
        r += [last] * (P - len(r))
        history = self._reference_history
        if not self.params.anticipate_hold_end and history and history[-1] == reference_now:
            # the reference holds: keep it until the preview window before it moves
            lead = self.params.hold_end_preview_samples
            for i, value in enumerate(r):
                if value != reference_now:
                    if i >= lead:
                        r[i:] = [reference_now] * (P - i)
                    break
        return r

    def _overshoot_guard(self, r: Sequence[float], pb0: float) -> list[float]:
        """sigma of the no-overshoot constraint per sample: the side of the reference the
        chamber approaches from, where the reference is ``overshoot_guard_bar`` away or
        more -- and on to the end of an approach already guarded: a chamber that has
        come within the guard of a hold has not passed it yet."""
        guard = self.params.overshoot_guard_bar
        held_value, held_side = self._guarded
        sigma = []
        for ri in r:
            gap = ri - pb0
            if gap > guard:
                sigma.append(1.0)
            elif gap < -guard:
                sigma.append(-1.0)
            elif held_side and ri == held_value and (gap > 0.0) - (gap < 0.0) == held_side:
                sigma.append(held_side)
            else:
                sigma.append(0.0)
        end = r[-1]
        side = sigma[-1]
        self._guarded = (end, side) if side else (held_value if end == held_value
                                                  else None, 0.0)
        return sigma

    # ----------------------------------------------------------------- simulation
    def _simulate(self, x0: tuple, moves: Sequence[float], name: str) -> _Plan:
        """The nonlinear prediction of ``moves`` (capacity-clipped) from
        ``x0 = (p_p, s, p_b, d)``, and the relay mode of every sample."""
        if self.compiled:
            return self._simulate_compiled(x0, moves, name)
        realised, pilots = self._pilot_path(x0[0], x0[1], moves)
        chambers, modes = self._chamber_path(x0[0], x0[2], x0[3], pilots)
        return _Plan(name, realised, pilots, chambers, modes)

    def _simulate_compiled(self, x0: tuple, moves: Sequence[float], name: str) -> _Plan:
        """:meth:`_pilot_path`, :meth:`_chamber_path` and the loops of :meth:`_score`
        in one compiled pass (the same arithmetic)."""
        n = len(moves)
        realised, pilots, chambers = np.empty(n), np.empty(n), np.empty(n)
        modes = np.empty(n, dtype=np.int64)
        context = self._score_context
        if context is None:
            r = sigma = self._kernel_cap_grid[:0]
            small = 0.0
        else:
            _r_list, r, sigma = context
            small = 0.5 * min(self._smallest_pulses)
        chamber = self.chamber
        terms = kernels.simulate_and_score(
            np.asarray(moves, dtype=float), x0[0], x0[1], x0[2],
            x0[3] * chamber.sample_time_s, self._kernel_stage, self._kernel_cap,
            self._capacities_nonnegative, self._kernel_chamber(), self._kernel_lag, r,
            sigma, small, self._last_direction,
            self._any_guarded, self.params.overshoot_allowance_bar, realised, pilots,
            chambers, modes)
        return _Plan(name, realised.tolist(), pilots.tolist(), chambers.tolist(),
                     modes.tolist(), score_terms=terms if context is not None else None)

    def _pilot_path(self, pp: float, s: float, moves: Sequence[float]
                    ) -> tuple[list[float], list[float]]:
        """The moves as the solenoids realise them (clipped to their capacity at the
        pilot pressure) and the pilot p_p(k+1..) they make (the pilot does not depend on
        the chamber)."""
        stage = self.pilot
        phi, eps = stage.carry, stage.carry_decay
        keep, gain = 1.0 - phi, 1.0 - eps
        top = stage.supply_gauge_bar
        inv, cells, cap_s, cap_e = stage.capacity_table()
        step_s, step_e = self._capacity_steps
        last = cells - 1
        realised = list(moves)
        pilots = [0.0] * len(realised)
        # with both capacities >= 0 a zero move is within them (no look-up), a move
        # up can only exceed the inlet's, a move down only the exhaust's
        nonnegative = self._capacities_nonnegative
        for k, w in enumerate(realised):
            if w == 0.0 and nonnegative:
                pp1 = pp + keep * w + phi * s
                pp = 0.0 if pp1 < 0.0 else (top if pp1 > top else pp1)
                pilots[k] = pp
                s = eps * s + gain * w
                continue
            x = pp * inv
            i = 0 if x <= 0.0 else (last if x >= cells else int(x))
            f = x - i
            if w > 0.0 and nonnegative:
                cs = cap_s[i] + f * step_s[i]
                if w > cs:
                    w = realised[k] = cs
            elif w < 0.0 and nonnegative:
                ce = cap_e[i] + f * step_e[i]
                if w < -ce:
                    w = realised[k] = -ce
            else:
                cs = cap_s[i] + f * step_s[i]
                if w > cs:
                    w = realised[k] = cs
                else:
                    ce = cap_e[i] + f * step_e[i]
                    if w < -ce:
                        w = realised[k] = -ce
            pp1 = pp + keep * w + phi * s
            pp = 0.0 if pp1 < 0.0 else (top if pp1 > top else pp1)
            pilots[k] = pp
            s = eps * s + gain * w
        return realised, pilots

    def _chamber_path(self, pp: float, pb: float, drift: float, pilots: Sequence[float]
                      ) -> tuple[list[float], list[int]]:
        """The chamber p_b(k+1..) behind the pilot path and the relay mode of every
        sample: :meth:`RelayChamberModel.step` with one sub-step, inlined (the same
        arithmetic; it is the innermost loop of the MPC)."""
        chamber = self.chamber
        inv, cells, ac, cc, rc, ae, ce, re = chamber.lag_table(1)
        sac, scc, src, sae, sce, sre = self._lag_steps
        dc, de = chamber.charge_deadband, chamber.exhaust_deadband
        bc, be = chamber.charge_band, chamber.exhaust_band
        full_c, full_e = dc + bc, de + be
        drift_step = drift * chamber.sample_time_s
        chambers = [0.0] * len(pilots)
        modes = [CLOSED] * len(pilots)
        for k, pp1 in enumerate(pilots):
            pb += drift_step
            lead = 0.5 * (pp + pp1) - pb
            if lead > dc:
                modes[k] = CHARGE_FULL if lead >= full_c else CHARGE
            elif lead < -de:
                modes[k] = EXHAUST_FULL if lead <= -full_e else EXHAUST
            else:
                chambers[k] = pb
                pp = pp1
                continue
            dq = pp1 - pp
            lead = pp + 0.5 * dq - pb
            if lead > dc or lead < -de:
                x = pb * inv
                if x <= 0.0:
                    i, f = 0, 0.0
                elif x >= cells:
                    i, f = cells - 1, 1.0
                else:
                    i = int(x)
                    f = x - i
                if lead > dc:
                    if lead - dc >= bc:
                        pb += bc * (rc[i] + f * src[i])
                    else:
                        a = ac[i] + f * sac[i]
                        pb = a * pb + (1.0 - a) * (pp - dc) + (cc[i] + f * scc[i]) * dq
                elif lead + de <= -be:
                    pb -= be * (re[i] + f * sre[i])
                else:
                    a = ae[i] + f * sae[i]
                    pb = a * pb + (1.0 - a) * (pp + de) + (ce[i] + f * sce[i]) * dq
            chambers[k] = pb
            pp = pp1
        return chambers, modes

    def _score(self, plan: _Plan, r: Sequence[float], sigma: Sequence[float]) -> float:
        """J of the module docstring on the plan's nonlinear prediction; one pass over
        the horizon: tracking, the worst overshoot, the moves and the solenoid openings
        (every move of at least half the smallest pulse in another direction than the
        move before, from the one open now)."""
        prm = self.params
        context = self._score_context
        if plan.score_terms is not None and context is not None and context[0] is r:
            cost, moves_sq, worst, openings = plan.score_terms
        else:
            cost, moves_sq, worst, openings = self._score_terms(plan, r, sigma)
        cost += prm.move_weight_per_bar2 * moves_sq
        rest = self.chamber.equilibrium(plan.pilot[-1], plan.chamber[-1], self._drift)
        cost += prm.terminal_weight * (rest - r[-1]) ** 2
        cost += prm.slack_linear_weight * worst + prm.slack_quadratic_weight * worst * worst
        cost += prm.switching_cost * openings
        if self._timing_gain > 0.0 and self._any_guarded:
            cost += self._timing_gain * self._timing_changes(plan.moves)
        plan.cost = cost
        return cost

    def _timing_changes(self, moves: Sequence[float]) -> float:
        """The sum of the squared changes of the moves, from the applied one: each
        change of the pilot's rate (bar per sample) that a command's timing spread turns
        into a pilot error (``command_delay_noise_s``, ``timing_weight``)."""
        previous = self._applied_move
        total = 0.0
        for w in moves:
            if w != previous:
                d = w - previous
                total += d * d
                previous = w
        return total

    def _score_terms(self, plan: _Plan, r: Sequence[float], sigma: Sequence[float]
                     ) -> tuple[float, float, float, int]:
        """The loops of :meth:`_score`: the sum of squared errors, of squared moves, the
        worst overshoot beyond the allowance and the solenoid openings."""
        cost = 0.0
        moves_sq = 0.0
        small = 0.5 * min(self._smallest_pulses)
        last = self._last_direction
        openings = 0
        chamber = plan.chamber
        for pb, ri, w in zip(chamber, r, plan.moves):
            e = pb - ri
            cost += e * e
            if w:
                moves_sq += w * w
                d = 0 if abs(w) < small else (1 if w > 0.0 else -1)
                if d and d != last:
                    openings += 1
                last = d
            else:
                last = 0
        worst = 0.0
        if self._any_guarded:
            allow = self.params.overshoot_allowance_bar
            for pb, ri, si in zip(chamber, r, sigma):
                if si:
                    v = si * (pb - ri) - allow
                    if v > worst:
                        worst = v
        return cost, moves_sq, worst, openings

    # ------------------------------------------------------------------------- QP
    def _qp_plan(self, x0: tuple[float, float, float], r: np.ndarray, sigma: np.ndarray,
                 sched_pilot: Sequence[float], sched_chamber: Sequence[float],
                 qp_modes: Sequence[int], name: str) -> _Plan:
        """The QP of the module docstring on the schedule (state at the start of each
        sample) and the modes as the QP models them (:meth:`_qp_modes`: every sample in
        the inlet's or the exhaust's band), simulated on the nonlinear model."""
        import quadprog

        problem = self._qp_problem(x0, r, sigma, sched_pilot, sched_chamber, qp_modes)
        if self._timing_gain > 0.0 and self._any_guarded:
            hess, linear, rows, bounds = problem
            linear = linear.copy()
            linear[0] += 2.0 * self._timing_gain * self._applied_move
            problem = (hess + self._timing_hessian, linear, rows, bounds)
        try:
            z = quadprog.solve_qp(*problem, 0)[0]
        except ValueError:
            z = np.zeros(self.n_moves + 2)  # infeasible only by rounding: do nothing
        self._qp_solves += 1
        return self._simulate(x0, z[self._block_of_index].tolist(), name)

    def _qp_problem(self, x0: tuple, r: np.ndarray, sigma: np.ndarray,
                    sched_pilot: Sequence[float], sched_chamber: Sequence[float],
                    qp_modes: Sequence[int]) -> tuple[np.ndarray, ...]:
        """(G, a, C, b) of ``quadprog.solve_qp``: the compiled set-up
        (:func:`pilot_mpc_kernels.qp_setup`) or the numpy one, the same problem to
        rounding."""
        pp0, s0, pb0, drift = x0
        chamber = self.chamber
        tc, te = chamber.time_constants(sched_chamber[-1])
        if self.compiled:
            return kernels.qp_setup(
                np.asarray(sched_pilot, dtype=float), np.asarray(sched_chamber, dtype=float),
                np.asarray(qp_modes, dtype=np.int64), r, sigma, self._any_guarded, pp0, s0,
                pb0, drift, chamber.sample_time_s, tc if qp_modes[-1] == CHARGE else te,
                self._kernel_chamber(), self._kernel_lag, self._kernel_cap_grid,
                self._kernel_cap, self._pilot_matrix, self._pilot_before,
                self._carry_gain, self._carry_before, self._kernel_block_start,
                self._terminal_outer, self._terminal_row, self._move_penalty,
                self._kernel_weights)
        nm = self.n_moves
        charge = [m == CHARGE for m in qp_modes]
        a_list, c_list = chamber.band_coefficients(sched_chamber, charge)
        a, c = np.array(a_list), np.array(c_list)
        dc, de = chamber.charge_deadband, chamber.exhaust_deadband
        off, side, limit = self._mode_constants(charge, dc, de)
        # the drift goes through the lag where a port is in its band (step's order): all
        # samples are modelled in a band (_qp_modes)
        incr = drift * chamber.sample_time_s * a
        mp, mp_before = self._pilot_matrix, self._pilot_before
        cp, cp_before = self._pilot_constants(x0)
        # p_b(i+1) = a_i p_b(i) + v_i, v = (1 - a - c) p_p(i) + c p_p(i+1) - (1 - a) o
        g = 1.0 - a - c
        v_mat = g[:, None] * mp_before + c[:, None] * mp
        v_const = g * cp_before + c * cp - (1.0 - a) * off + incr
        phi_mat, decay = self._transition(a)
        mb = phi_mat @ v_mat
        cb = phi_mat @ v_const + decay * pb0
        # cost: tracking, moves, terminal rest pressure (RelayChamberModel.equilibrium on
        # the side of the dead band the last sample is modelled on)
        if charge[-1]:
            t_const = float(cp[-1]) - dc + min(drift, 0.0) * tc
        else:
            t_const = float(cp[-1]) + de + max(drift, 0.0) * te
        hess = self._hessian_template.copy()
        grad = self._gradient_template.copy()
        hess[:nm, :nm] = 2.0 * (mb.T @ mb + self._terminal_outer) + self._move_penalty
        grad[:nm] = 2.0 * (mb.T @ (cb - r) + self._terminal_row * (t_const - float(r[-1])))
        rows, bounds = self._qp_constraints(x0, r, sigma, sched_pilot, side, limit, mb, cb,
                                            cp)
        return hess, -grad, np.ascontiguousarray(rows.T), bounds

    def _mode_constants(self, charge: list[bool], dc: float, de: float
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per sample of a QP's modes: the relay offset (delta_c or -delta_e), the side of
        the band constraint (-1 inlet, +1 exhaust) and its limit (B + delta). They
        depend on the modes and the dead bands only, and a few mode sequences (a
        charge, an exhaust, the turn between them) recur sample after sample: kept."""
        key = (dc, de, *charge)
        cached = self._mode_constants_of.get(key)
        if cached is None:
            if len(self._mode_constants_of) >= 256:
                self._mode_constants_of.clear()
            lim_c = self.chamber.charge_band + dc
            lim_e = self.chamber.exhaust_band + de
            cached = self._mode_constants_of[key] = (
                np.array([dc if up else -de for up in charge]),
                np.array([-1.0 if up else 1.0 for up in charge]),
                np.array([lim_c if up else lim_e for up in charge]))
        return cached

    def _pilot_constants(self, x0) -> tuple[np.ndarray, np.ndarray]:
        """The pilot without moves, p_p(i+1) and p_p(i) = pp0 + carry s0: the same for
        every QP of a sample, computed once."""
        cached = self._pilot_constants_of
        if cached is None or cached[0] is not x0:
            pp0, s0 = x0[0], x0[1]
            cached = self._pilot_constants_of = (
                x0, pp0 + self._carry_gain * s0, pp0 + self._carry_before * s0)
        return cached[1], cached[2]

    def _transition(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """phi[i, j] = a_{j+1} ... a_i (i >= j, else 0) and the products a_0 ... a_i:
        ratios of the cumulative product (one division instead of P^2 exponentials),
        through logarithms only where the product would underflow (a long horizon of
        fast lags)."""
        decay = np.multiply.accumulate(a)
        if decay[-1] > 1e-250:
            # every ratio finite (at most 1e250): the upper triangle zeroed by a product
            phi = np.divide.outer(decay, decay)
            phi *= self._tril_float
            return phi, decay
        log_a = np.add.accumulate(np.log(a))
        # i >= j: log_a[i] - log_a[j] <= 0; the upper triangle (masked) clipped to 0 so
        # that it does not overflow
        exponent = np.minimum(np.subtract.outer(log_a, log_a), 0.0)
        return np.where(self._tril_mask, np.exp(exponent), 0.0), np.exp(log_a)

    def _qp_constraints(self, x0, r: np.ndarray, sigma: np.ndarray,
                        sched_pilot: Sequence[float], side: np.ndarray, limit: np.ndarray,
                        mb: np.ndarray, cb: np.ndarray, cp: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
        """The QP's inequality rows (C z >= b, z = moves and the two slacks) and bounds,
        in one array whose constant entries are built once: per sample the no-overshoot
        row (sigma 0: the redundant s_os >= -eps_os) and the relay-band row, the
        solenoids' capacities per block, the slacks' signs."""
        pp0, s0 = x0[0], x0[1]
        nm, P = self.n_moves, self.P
        rows = self._rows_template.copy()
        bounds = self._bounds_template.copy()
        # no overshoot: sigma (p_b - r) <= eps_os + s_os (without a guarded sample all
        # rows are the redundant s_os >= -eps_os: the template's)
        if self._any_guarded:
            rows[:P, :nm] = -sigma[:, None] * mb
            bounds[:P] = sigma * (cb - r) - self.params.overshoot_allowance_bar
        # relay in its proportional band, by the mode of the sample:
        # p_p - p_b <= B_c + delta_c + s_band (inlet), p_b - p_p <= B_e + delta_e + s_band
        rows[P:2 * P, :nm] = side[:, None] * (self._pilot_matrix - mb)
        bounds[P:2 * P] = -side * (cp - cb) - limit
        # what the solenoids can do from the (linearised) pilot at each block's start:
        # w_j <= cs + ds (p - p_bar) and w_j >= -(ce + de (p - p_bar))
        carry = self._carry_before_starts
        cells, grid_step, cap_s, cap_e = self._capacity_grid
        step_s, step_e = self._capacity_steps
        cs, ce, ds, de, p_const = [], [], [], [], []
        for j, i0 in enumerate(self._block_start):
            # PilotStage.capacity_with_slope(p_bar), inlined: its cell rule, its arithmetic
            p_bar = sched_pilot[i0] if j else pp0
            x = p_bar / grid_step
            if x <= 0.0:
                i, f = 0, 0.0
            else:
                i = int(x)
                if i >= cells:
                    i, f = cells - 1, 1.0
                else:
                    f = x - i
            d_s, d_e = step_s[i], step_e[i]
            cs.append(cap_s[i] + f * d_s)
            ce.append(cap_e[i] + f * d_e)
            ds.append(d_s / grid_step)
            de.append(d_e / grid_step)
            p_const.append(pp0 + carry[j] * s0 - p_bar)
        capacity, slope, offset = np.array([cs + ce, ds + de, p_const + p_const])
        rows[2 * P:2 * P + 2 * nm, :nm] = self._capacity_eye + slope[:, None] * self._capacity_rows
        bounds[2 * P:2 * P + 2 * nm] = -(capacity + slope * offset)
        return rows, bounds

    # ------------------------------------------------------------------------ step
    def step(self, estimate, reference_now: float, preview: Sequence[float] = ()
             ) -> PilotMpcResult:
        """One sample from the estimate (``pilot_bar``, ``chamber_bar``, openings), the
        reference now and its preview (bar gauge)."""
        t0 = time.perf_counter()
        self._qp_solves = 0
        prm = self.params
        if prm.flow_gain_prior_bar > 0.0:
            self._learn_flow_gains(estimate)
        stage, chamber = self.pilot, self.chamber
        # the plan starts when its first command acts (d after the sample)
        pp0, a_s, a_e, pb0 = self.state_at_command(estimate)
        self._drift = drift = float(estimate.drift_bar_per_s)
        s0 = stage.carry_state(pp0, a_s, a_e)
        x0 = (pp0, s0, pb0, drift)
        self._smallest_pulses = stage.minimum_pulse(pp0)
        held = bool(self._reference_history) and self._reference_history[-1] == reference_now
        self._held_samples = self._held_samples + 1 if held else 0
        if prm.rest_learning_rate > 0.0:
            self._learn_rest(pp0, pb0, s0)
        if prm.speed_learning_prior_bar > 0.0:
            self._learn_speed(estimate)
        r_list = self.horizon_reference(float(reference_now), preview)
        self._reference_history = [float(reference_now)]
        P = self.P
        sigma_list = self._overshoot_guard(r_list, pb0)
        self._any_guarded = any(sigma_list)
        r_array, sigma_array = np.array(r_list), np.array(sigma_list)
        # what the compiled simulation scores its plans against (_score)
        self._score_context = (r_list, r_array, sigma_array)
        target = r_list[-1]
        if max(r_list) <= 0.0 and reference_now <= 0.0:
            return self._vent(x0, t0)
        plans = [self._simulate(x0, [0.0] * P, "hold")]
        up = target > pb0
        pilot_goal = target + chamber.charge_deadband if up else (
            target - chamber.exhaust_deadband)
        landing = self._landing_moves(pp0, s0, pilot_goal)
        # a plan without a move is "hold" again (same prediction and cost; "hold", first,
        # wins the tie): not simulated twice
        if any(landing):
            plans.append(self._simulate(x0, landing, "land"))
        band = prm.hold_band_bar
        at_hold = (all(v == target for v in r_list) and abs(target - pb0) <= band
                   and abs(chamber.equilibrium(pp0, pb0, drift) - target) <= band
                   and abs(s0) < 1e-3)
        if not at_hold:
            carried = self._plan.moves[1:] + [0.0] if self._plan is not None else None
            if carried is not None and any(carried):
                # the previous plan, carried on: a plan stays the choice until a better one
                # is found, so the valve does not alternate between strategies
                plans.append(self._simulate(x0, carried, "carry_on"))
            plans.extend(self._qp_plans(x0, r_list, r_array, sigma_array))
        self._expected_reference = r_list
        best = None
        for plan in plans:
            for variant in self._realisable(plan, x0):
                cost = self._score(variant, r_list, sigma_list)
                if best is None or cost < best.cost:
                    best = variant
        self._plan = best
        w0 = best.moves[0]
        if w0 == 0.0:
            u = 0.0
        else:
            duty = min(stage.duty_for_increment(pp0, w0), 1.0)
            u = duty if w0 > 0.0 else -duty
        self._last_direction = 0 if u == 0.0 else (1 if u > 0.0 else -1)
        self._applied_duties = duties_from_u(u, stage.pwm_deadband)
        self._applied_move = w0
        return PilotMpcResult(
            u=u, increment_bar=w0, candidate=best.name, cost=best.cost,
            predicted_pilot_bar=np.array(best.pilot),
            predicted_chamber_bar=np.array(best.chamber), qp_solves=self._qp_solves,
            compute_time_s=time.perf_counter() - t0)

    def _learn_rest(self, pp0: float, pb0: float, s0: float) -> None:
        """Offset-free holds: a chamber at rest (reference held, solenoids closed, the
        estimate still) farther from the pilot than the modelled dead band says the relay
        does not open there (a sink after the charge's heating that the inlet does not
        make up for, spool friction): widen the MPC's band towards that lead, so that the
        next landings put the pilot where the chamber really rests. Only widened, and
        below ``rest_deadband_limit_bar``."""
        prm = self.params
        previous, self._last_chamber = self._last_chamber, pb0
        if (self._held_samples < prm.rest_learning_after_samples or abs(s0) > 1e-6
                or previous is None or abs(pb0 - previous) > 2e-4):
            return
        chamber = self.chamber
        lead = pp0 - pb0
        limit = prm.rest_deadband_limit_bar
        rate = prm.rest_learning_rate
        if chamber.charge_deadband < lead < limit:
            chamber.charge_deadband += rate * (lead - chamber.charge_deadband)
        elif chamber.exhaust_deadband < -lead < limit:
            chamber.exhaust_deadband += rate * (-lead - chamber.exhaust_deadband)

    def _learn_speed(self, estimate) -> None:
        """The chamber's charge speed from the samples the relay's inlet was fully open
        in: there the chamber's travel does not depend on the pilot (the lead is beyond
        the band), so the estimate's travel over the identified table's prediction of it
        is the chamber's speed against the table's (a chamber of another volume: every
        time constant by the same factor). A ratio of sums over the charges seen,
        started at the table's speed with the weight of ``speed_learning_prior_bar`` of
        travel; the MPC's model takes it, in steps of ``_SPEED_STEP``, once it is
        farther from the table's than ``speed_tolerance`` (doc/mpc.md 12.9)."""
        pp, pb = float(estimate.pilot_bar), float(estimate.chamber_bar)
        drift = float(estimate.drift_bar_per_s)
        previous, self._speed_previous = self._speed_previous, (pp, pb, drift)
        if previous is None:
            return
        pp_prev, pb_prev, drift_prev = previous
        table = self._identified_chamber
        if 0.5 * (pp_prev + pp) - pb_prev - table.charge_deadband < table.charge_band:
            return
        drift_step = drift_prev * table.sample_time_s
        predicted = table.step(pb_prev, pp_prev, pp, 1, drift_prev) - pb_prev - drift_step
        if predicted <= 0.0:
            return
        evidence = self._speed_evidence
        evidence[0] += pb - pb_prev - drift_step
        evidence[1] += predicted
        prm = self.params
        limit = prm.speed_factor_limit
        ratio = min(max(evidence[0] / evidence[1], 1.0 / limit), limit)
        speed = (1.0 if abs(ratio - 1.0) <= prm.speed_tolerance
                 else round(ratio / _SPEED_STEP) * _SPEED_STEP)
        if speed != self.speed:
            self._apply_speed(speed)

    def _learn_flow_gains(self, estimate) -> None:
        """The solenoids' flow gains from the estimate's pilot: over a sample in which
        the valve file's pilot stage moves the pilot by at least
        ``_FLOW_GAIN_MIN_CHANGE_BAR`` for the duties that acted (a pulse), the estimate's
        pilot change over the stage's is the gain of the solenoid that made it (the
        estimator's pilot model learns it from the chamber, ``FlowGainLearner``). A
        ratio of sums per solenoid started at 1 with the weight of
        ``flow_gain_prior_bar`` of pilot change; the MPC's pilot model takes it, in steps
        of ``_FLOW_GAIN_STEP``, once it is farther from 1 than
        ``planned_flow_gain_tolerance``
        (doc/mpc.md 12.10)."""
        pp, a_s, a_e = (float(estimate.pilot_bar), float(estimate.supply_opening),
                        float(estimate.exhaust_opening))
        acting = self._applied_duties        # the duties of the last command
        previous, self._gain_previous = self._gain_previous, (
            pp, a_s, a_e, acting, float(estimate.chamber_bar))
        if previous is None:
            return
        pp_prev, a_s_prev, a_e_prev, before, pb_prev = previous
        if self._identified_chamber.mode(pp_prev, pb_prev) in (CHARGE, EXHAUST):
            # a port in its band: the estimator's pilot is corrected by the chamber there,
            # by its speed's error too (a chamber of another volume)
            return
        stage = self._nominal_pilot
        if self.command_delay_s > 0.0:
            modelled = stage.advance_delayed(pp_prev, a_s_prev, a_e_prev, before, acting,
                                             self.command_delay_s)[0] - pp_prev
        else:
            modelled = stage.advance(pp_prev, a_s_prev, a_e_prev, *acting)[0] - pp_prev
        if abs(modelled) < _FLOW_GAIN_MIN_CHANGE_BAR:
            return
        side = 0 if modelled > 0.0 else 1
        evidence = self._gain_evidence[side]
        evidence[0] += (pp - pp_prev) if side == 0 else (pp_prev - pp)
        evidence[1] += abs(modelled)
        tolerance = self.params.planned_flow_gain_tolerance
        gains = []
        for measured, model in self._gain_evidence:
            ratio = min(max(measured / model, 0.5), 2.0)
            gains.append(1.0 if abs(ratio - 1.0) <= tolerance
                         else round(round(ratio / _FLOW_GAIN_STEP) * _FLOW_GAIN_STEP, 6))
        if tuple(gains) != self.flow_gains:
            self._apply_flow_gains(tuple(gains))

    def _apply_flow_gains(self, gains: tuple[float, float]) -> None:
        """The MPC's pilot model at these flow gains (:meth:`PilotStage.with_flow_gains`),
        with the tables of its hot loops (the solenoids' lag is the same)."""
        stage = self.pilot = self._nominal_pilot.with_flow_gains(*gains)
        self.flow_gains = gains
        _inv, cap_cells, cap_s, cap_e = stage.capacity_table()
        step_s = [b - a for a, b in zip(cap_s, cap_s[1:])]
        step_e = [b - a for a, b in zip(cap_e, cap_e[1:])]
        self._capacity_steps = (step_s, step_e)
        self._capacity_grid = (cap_cells, stage.supply_gauge_bar / cap_cells, cap_s, cap_e)
        self._capacities_nonnegative = min(cap_s) >= 0.0 and min(cap_e) >= 0.0
        self._kernel_cap = np.array([cap_s, cap_e, step_s + [0.0], step_e + [0.0]])

    def _apply_speed(self, charge_speed: float) -> None:
        """The MPC's chamber model at this charge speed (the learnt dead bands kept),
        with the tables of its hot loops; the models are kept once built."""
        entry = self._speed_models.get(charge_speed)
        if entry is None:
            if len(self._speed_models) >= 64:
                self._speed_models.clear()
            model = (self._identified_chamber if charge_speed == 1.0
                     else self._identified_chamber.with_speed(charge_speed, 1.0))
            _inv, _cells, *columns = model.lag_table(1)
            steps = tuple([b - a for a, b in zip(col, col[1:])] for col in columns)
            kernel_lag = np.array(columns + [st + [0.0] for st in steps])
            entry = self._speed_models[charge_speed] = (model, steps, kernel_lag)
        model, self._lag_steps, self._kernel_lag = entry
        chamber = copy.copy(model)
        chamber.charge_deadband = self.chamber.charge_deadband
        chamber.exhaust_deadband = self.chamber.exhaust_deadband
        self.chamber = chamber
        self.speed = charge_speed

    def _vent(self, x0, t0: float) -> PilotMpcResult:
        """The vented chamber: the exhaust solenoid held open. The relay vents the chamber
        only while it is above the pilot by the dead band, so the pilot goes all the way
        to the atmosphere (a pilot left a little above it keeps the chamber up)."""
        plan = self._simulate(x0, [-1.0e9] * self.P, "vent")
        self._plan = None
        self._last_direction = -1
        self._applied_duties = (0.0, 1.0)
        self._applied_move = plan.moves[0]
        self._expected_reference = None
        return PilotMpcResult(
            u=-1.0, increment_bar=plan.moves[0], candidate="vent", cost=0.0,
            predicted_pilot_bar=np.array(plan.pilot),
            predicted_chamber_bar=np.array(plan.chamber), qp_solves=0,
            compute_time_s=time.perf_counter() - t0)

    def _landing_moves(self, pp0: float, s0: float, goal: float) -> list[float]:
        """Moves that take the pilot straight to ``goal`` as fast as the solenoids can,
        counting the pilot change the open solenoids still make. A change smaller than
        one pulse can make is made of two realisable pulses: past the goal, and back."""
        stage = self.pilot
        need = goal - pp0 - stage.carry * s0 / (1.0 - stage.carry_decay)
        moves = []
        pp = pp0
        second = False  # the move is the second pulse of a pair: exactly the rest
        for k in range(self.P):
            if need == 0.0:
                # at the goal: every move from here on is 0
                moves += [0.0] * (self.P - k)
                break
            cs, ce = stage.capacity(pp)
            w = cs if need > cs else (-ce if need < -ce else need)
            if w != 0.0 and not second:
                small_s, small_e = stage.minimum_pulse(pp)
                same, other = (small_s, small_e) if w > 0.0 else (small_e, small_s)
                if abs(w) < same:
                    if abs(w) < _LANDING_TOLERANCE_BAR:
                        w = 0.0
                    else:
                        # past the goal by at least the other direction's smallest pulse
                        # (with a margin: it is taken at the pilot there)
                        w = math.copysign(max(same, abs(w) + 1.1 * other), w)
                        second = True
            elif second:
                second = False
            moves.append(w)
            need -= w
            pp += w
        return moves

    def _qp_plans(self, x0, r_list: list[float], r: np.ndarray, sigma: np.ndarray
                  ) -> list[_Plan]:
        """QP plans on the previous plan's schedule and on the reference's direction.

        A schedule is the state at the start of each sample of the horizon: the previous
        plan (made one sample ago, so its prediction i is this sample's state i) and its
        modes shifted by one sample; without a previous plan, the present state.
        """
        pp0, s0, pb0, _drift = x0
        P = self.P
        plans = []
        if self._plan is not None:
            prev = self._plan
            sched_p, sched_b = prev.pilot, prev.chamber
            modes = prev.modes[1:] + prev.modes[-1:]
        else:
            sched_p, sched_b = [pp0] * P, [pb0] * P
            modes = None
        # the reference's direction is tried when the previous plan did not expect this
        # reference (a jump, the end of a hold) or there is none
        expected = self._expected_reference
        surprised = modes is None or expected is None or any(
            abs(a - b) > 1e-9 for a, b in zip(r_list[:-1], expected[1:]))
        toward = None
        if surprised:
            toward = [CHARGE if ri >= pb else EXHAUST for ri, pb in zip(r_list, sched_b)]
        for name, m in (("qp", modes), ("qp_toward", toward)):
            if m is None:
                continue
            qp_modes = self._qp_modes(m, sched_p, sched_b)
            # (the schedule may be the re-scheduled one of the "qp" plan here)
            if name == "qp_toward" and modes is not None and qp_modes == self._qp_modes(
                    modes, sched_p, sched_b):
                continue
            plan = self._qp_plan(x0, r, sigma, sched_p, sched_b, qp_modes, name)
            for _ in range(self.params.relinearize):
                new_p, new_b = [pp0] + plan.pilot[:-1], [pb0] + plan.chamber[:-1]
                new_modes = self._qp_modes(plan.modes, new_p, new_b)
                if new_modes == qp_modes:
                    break
                sched_p, sched_b, qp_modes = new_p, new_b, new_modes
                plan = self._qp_plan(x0, r, sigma, sched_p, sched_b, qp_modes, name)
            plans.append(plan)
        return plans

    def _qp_modes(self, modes: Sequence[int], sched_pilot: Sequence[float],
                  sched_chamber: Sequence[float]) -> list[int]:
        """The modes as the QP models them: a fully open port by its proportional band
        (with the band constraint; the lead beyond the band does not move the chamber
        faster, it only has to be vented again), the dead band by the port whose edge
        the lead is nearer (a pilot the chamber does not feel would be free to the QP,
        and at rest on an edge the two agree)."""
        chamber = self.chamber
        middle = 0.5 * (chamber.charge_deadband - chamber.exhaust_deadband)
        out = []
        for m, pp, pb in zip(modes, sched_pilot, sched_chamber):
            if m == CHARGE_FULL:
                m = CHARGE
            elif m == EXHAUST_FULL:
                m = EXHAUST
            elif m == CLOSED:
                m = CHARGE if pp - pb >= middle else EXHAUST
            out.append(m)
        return out

    def _realisable(self, plan: _Plan, x0) -> list[_Plan]:
        """The plan, or for a first move inside the PWM dead band the plan with its first
        move at 0 and at the smallest pulse."""
        w0 = plan.moves[0]
        if w0 == 0.0:
            return [plan]
        small_s, small_e = self._smallest_pulses   # at x0's pilot
        smallest = small_s if w0 > 0.0 else small_e
        if abs(w0) >= smallest:
            return [plan]
        out = []
        for first, tag in ((0.0, "0"), (math.copysign(smallest, w0), "min")):
            moves = [first] + plan.moves[1:]
            out.append(self._simulate(x0, moves, f"{plan.name}_{tag}"))
        return out


class PilotRelayController:
    """Estimator and MPC of the pilot-relay design in one object.

    The ``kalman_estimator`` and ``gs_mpc`` nodes run the two halves in two processes;
    this runs them in one, with the same arithmetic: the estimate reaches the MPC as the
    published state (:meth:`PilotEstimate.from_state`), the estimator's time update takes
    the duties of the PWM rule (section 2.2) that the command gets.
    """

    def __init__(self, estimator: PilotRelayEstimator, mpc: PilotMpc, *,
                 pwm_deadband: float = DEFAULT_DEADBAND):
        self.estimator = estimator
        self.mpc = mpc
        self.pwm_deadband = pwm_deadband
        self._started = False

    def reset(self) -> None:
        """Start again at the next measurement."""
        self.mpc.reset()
        self._started = False

    def step(self, y_measured: float, reference: float, preview: Sequence[float] = ()
             ) -> PilotMpcResult:
        """One sample: measurement update, MPC, time update with the applied duties.
        Pressures gauge bar; ``preview`` the reference at the next samples."""
        if not self._started:
            # start at rest at the first measurement (a filter started elsewhere would
            # see an innovation of whole bars and kick the valve)
            self.estimator.reset(y_measured)
            self._started = True
        estimate = self.estimator.correct(y_measured)
        result = self.mpc.step(PilotEstimate.from_state(estimate.state), reference, preview)
        self.estimator.predict(*duties_from_u(result.u, self.pwm_deadband))
        return result

    def make_step(self, y_measured: float, reference: float,
                  preview: Sequence[float] = ()) -> float:
        """do-mpc style: the command for this sample."""
        return self.step(y_measured, reference, preview).u
