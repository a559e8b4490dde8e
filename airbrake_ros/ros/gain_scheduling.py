"""The parameters of the gain-scheduled controller, declared on ``kalman_estimator`` and
``gs_mpc``; the designs themselves come from :mod:`airbrake_ros.core.control.designs`, the
model files from :mod:`airbrake_ros.system.lpv_file` and
:mod:`airbrake_ros.system.pilot_relay_files`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from airbrake_ros.core.control.designs import GainScheduleSettings, build_designs, build_pilot_relay
from airbrake_ros.core.control.kalman import KalmanParameters
from airbrake_ros.core.control.mpc import MpcParameters
from airbrake_ros.core.control.pilot_kalman import PilotKalmanParameters
from airbrake_ros.core.control.pilot_mpc import PilotMpcParameters
from airbrake_ros.core.control.scheduling import ControllerDesign, SchedulingParameters
from airbrake_ros.core.models.pilot_relay import (
    PilotStage,
    RelayChamberModel,
    RelayChamberParameters,
)
from airbrake_ros.core.parameters import specs
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.ros import params as ros_params
from airbrake_ros.system.lpv_file import load_model_parameter
from airbrake_ros.system.pilot_relay_files import load_pilot_relay

#: A measured supply pressure this far (Pa) from the one the pilot stage was built for
#: rebuilds it (the regulator's ripple does not).
SUPPLY_TOLERANCE_PA = 2000.0


def _knobs(cls, is_knob) -> tuple[str, ...]:
    return tuple(s.name for s in specs(cls) if is_knob(s.name))


#: The pilot-relay MPC's tuning knobs, changeable while gs_mpc runs: its weights, costs and
#: bounds (names ending in weight, _per_bar2, _cost, _bar); the horizon, the move blocks
#: and the relinearisations shape the problem: set at start.
PILOT_MPC_TUNING = _knobs(PilotMpcParameters,
                          lambda n: n.endswith(("weight", "_per_bar2", "_cost", "_bar")))
#: The pilot-relay filter's covariances, changeable while kalman_estimator runs (the
#: estimate keeps its state): its process and measurement noises; the initial covariance
#: and the substeps are set at start.
PILOT_KALMAN_TUNING = _knobs(PilotKalmanParameters, lambda n: "noise" in n)


@dataclass
class DeclaredController:
    """Everything both nodes declare, and the models of the chosen design."""

    settings: GainScheduleSettings
    scheduling: SchedulingParameters
    pilot_mpc: PilotMpcParameters
    pilot_kalman: PilotKalmanParameters
    designs: list[ControllerDesign] | None = None   # second_order
    valve: PlantParameters | None = None            # pilot_relay
    relay: RelayChamberParameters | None = None     # pilot_relay
    files: tuple[Path, ...] = ()

    @property
    def pilot_relay(self) -> bool:
        return self.settings.design == "pilot_relay"

    def pilot_relay_models(self, supply_gauge_pa: float | None = None
                           ) -> tuple[PilotStage, RelayChamberModel]:
        """The pilot-relay model at the measured supply pressure (default the file's)."""
        return build_pilot_relay(self.valve, self.relay, supply_gauge_pa=supply_gauge_pa)

    def supply_changed(self, stage: PilotStage, supply_gauge_pa: float) -> bool:
        """Whether a measured supply pressure asks for a new pilot stage."""
        return abs(supply_gauge_pa - stage.supply_gauge_bar * PA_PER_BAR) > SUPPLY_TOLERANCE_PA


def declare_designs(node, *, on_mpc_tuning: Callable | None = None,
                    on_filter_tuning: Callable | None = None,
                    declare_set: Callable | None = None) -> Callable[[], DeclaredController]:
    """Declare the shared parameters of both designs (a node's file may set either); the
    loader it returns loads the models of the chosen one from the parameters as they are
    then (a managed node calls it when it configures); a bad file is a ParameterError
    naming its parameter. ``on_mpc_tuning`` / ``on_filter_tuning``: the node applies
    changes of the pilot-relay MPC's / filter's tuning knobs while it runs (told the new
    parameters). ``declare_set(cls, **kwargs)``: how a set is declared (a managed node's
    :meth:`~airbrake_ros.ros.managed.ManagedNode.declare_set`)."""
    if declare_set is None:
        def declare_set(cls, **kwargs):
            return ros_params.DeclaredParameters(node, cls, **kwargs)
    settings = declare_set(GainScheduleSettings)
    scheduling = declare_set(SchedulingParameters)
    mpc_common = declare_set(MpcParameters)
    kalman = declare_set(KalmanParameters)
    pilot_mpc = declare_set(PilotMpcParameters, on_change=on_mpc_tuning,
                            dynamic=PILOT_MPC_TUNING if on_mpc_tuning else False)
    pilot_kalman = declare_set(PilotKalmanParameters, on_change=on_filter_tuning,
                               dynamic=PILOT_KALMAN_TUNING if on_filter_tuning else False)

    def load() -> DeclaredController:
        declared = DeclaredController(settings.value, scheduling.value, pilot_mpc.value,
                                      pilot_kalman.value)
        if declared.pilot_relay:
            declared.valve, declared.relay, valve_file, relay_file = load_pilot_relay(
                settings.value.valve_model_path, settings.value.relay_model_path)
            declared.files = (valve_file, relay_file)
        else:
            model, path = load_model_parameter(settings.value.lpv_model_path)
            declared.designs = build_designs(settings.value, model, mpc_common.value,
                                             kalman.value)
            declared.files = (path,)
        return declared
    return load
