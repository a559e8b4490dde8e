"""Topic and service names of the bench, defined once.

Changed the ROS way, by remapping (``--ros-args -r /brake/chamber_pressure:=/bench2/p``).
"""

CHAMBER_PRESSURE = "/brake/chamber_pressure"
SUPPLY_PRESSURE = "/brake/supply_pressure"
REFERENCE_PRESSURE = "/brake/reference_pressure"
REFERENCE_PREVIEW = "/brake/reference_preview"
VALVE_COMMAND = "/brake/valve_command"
VALVE_STATE = "/brake/valve_state"
CONTROLLER_STATUS = "/brake/controller_status"
STATE_ESTIMATE = "/brake/state_estimate"
DIAGNOSTICS = "/diagnostics"
# The valve side's protection (doc/safety.md): latched topics and the services that
# plant_sim and can_bridge both offer under these names.
EMERGENCY_STOP = "/brake/emergency_stop"
VALVE_OWNER = "/brake/valve_owner"
VALVE_ARM = "/brake/valve/arm"
VALVE_SWITCH_OWNER = "/brake/valve/switch_owner"
VALVE_EMERGENCY_STOP = "/brake/valve/emergency_stop"
VALVE_RESET = "/brake/valve/reset"
CLOCK = "/clock"
# What every ROS 2 node publishes itself (logging, parameter changes).
ROSOUT = "/rosout"
PARAMETER_EVENTS = "/parameter_events"

# What `airbrake bench` records and waits for the recorder to have matched.
RECORDED = (CHAMBER_PRESSURE, SUPPLY_PRESSURE, VALVE_STATE, VALVE_COMMAND,
            CONTROLLER_STATUS, REFERENCE_PRESSURE, REFERENCE_PREVIEW, CLOCK)
