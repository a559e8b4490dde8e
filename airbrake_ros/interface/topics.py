"""Topic and service names of the bench, defined once.

The bench's names are relative: a node resolves them in its namespace, so
``--ros-args -r __ns:=/bench2`` (or a launch file's ``namespace``) moves a whole bench,
topics, services and diagnostics, and two benches share a domain. In the root namespace
they are ``/brake/...`` and ``/diagnostics``. A single name is changed by remapping
(``-r brake/chamber_pressure:=/bench2/p``).

``/clock`` stays absolute, as ROS's time source subscribes to it: a namespaced bench in
lockstep moves it too with ``-r /clock:=clock`` (what :func:`clock_remap` gives).
``/rosout`` and ``/parameter_events`` are rcl's own, absolute.

Bags record resolved names: code that reads a bag by these names resolves them with the
bench's namespace (:func:`resolve`).
"""

CHAMBER_PRESSURE = "brake/chamber_pressure"
SUPPLY_PRESSURE = "brake/supply_pressure"
REFERENCE_PRESSURE = "brake/reference_pressure"
REFERENCE_PREVIEW = "brake/reference_preview"
VALVE_COMMAND = "brake/valve_command"
VALVE_STATE = "brake/valve_state"
CONTROLLER_STATUS = "brake/controller_status"
STATE_ESTIMATE = "brake/state_estimate"
DIAGNOSTICS = "diagnostics"
# The valve side's protection (doc/safety.md): latched topics and the services that
# plant_sim and can_bridge both offer under these names.
EMERGENCY_STOP = "brake/emergency_stop"
VALVE_OWNER = "brake/valve_owner"
VALVE_ARM = "brake/valve/arm"
VALVE_SWITCH_OWNER = "brake/valve/switch_owner"
VALVE_EMERGENCY_STOP = "brake/valve/emergency_stop"
VALVE_RESET = "brake/valve/reset"
CLOCK = "/clock"
# What every ROS 2 node publishes itself (logging, parameter changes).
ROSOUT = "/rosout"
PARAMETER_EVENTS = "/parameter_events"

# What `airbrake bench` records and waits for the recorder to have matched.
RECORDED = (CHAMBER_PRESSURE, SUPPLY_PRESSURE, VALVE_STATE, VALVE_COMMAND,
            CONTROLLER_STATUS, REFERENCE_PRESSURE, REFERENCE_PREVIEW, CLOCK)


def normalize_namespace(namespace: str | None) -> str:
    """``""``, ``"/"`` or ``None``: the root ``"/"``; ``"bench2"`` or ``"/bench2/"``:
    ``"/bench2"``."""
    stripped = (namespace or "").strip("/")
    return "/" + stripped if stripped else "/"


def resolve(name: str, namespace: str | None = "/") -> str:
    """The absolute name a node in ``namespace`` gives the relative ``name`` (as in a bag);
    an absolute name stays as it is."""
    if name.startswith("/"):
        return name
    ns = normalize_namespace(namespace)
    return (ns if ns == "/" else ns + "/") + name


def clock_remap(namespace: str | None) -> list[str]:
    """The ``--ros-args`` that move ``/clock`` into a bench's namespace (none for the
    root namespace)."""
    return [] if normalize_namespace(namespace) == "/" else ["-r", f"{CLOCK}:=clock"]
