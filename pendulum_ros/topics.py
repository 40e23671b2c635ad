"""Names and types of the graph's topics (relative names; see msg_docs/topics.md).

Shared by the nodes, the bag writer and the tools so a simulated run and a
graph run produce the same bag layout.

The protocol (what the loop's nodes read): ``joint_states``, ``state_estimate``,
``<controller>/command_stamped``, ``command_stamped``, ``supervisor/mode`` (and its number,
``supervisor/mode_id``), ``supervisor/reference``, ``driver/status``, ``driver/epoch``. The conveniences
(per sample, for people, plots, bags and tests; published only while someone subscribes):
``command``, ``lqr/command``, ``dynamic/command``, ``reference``,
``sim/ground_truth`` and, in lockstep, ``clock``.
"""

from __future__ import annotations

JOINT_STATES = "joint_states"  # sensor_msgs/JointState, measured positions (driver)
STATE_ESTIMATE = "state_estimate"  # sensor_msgs/JointState, positions + velocities (estimator)
COMMAND = "command"  # std_msgs/Float64, u the supervisor sent (for people, plots, bags)
COMMAND_STAMPED = (
    "command_stamped"  # sensor_msgs/JointState, the same u stamped with the sample it answers (the driver's input)
)
REFERENCE = "reference"  # std_msgs/Float64, the reference of each sample (for people, plots, bags)
SETPOINT = "supervisor/reference"  # std_msgs/Float64, the same on change (latched): what the controllers read
MODE = "supervisor/mode"  # std_msgs/String, the supervisor's mode
MODE_ID = "supervisor/mode_id"  # std_msgs/UInt8, the same mode as a number (MODE_IDS), for plotting tools
GROUND_TRUTH = "sim/ground_truth"  # sensor_msgs/JointState, true state (sim driver only)
LQR_COMMAND = "lqr/command"  # std_msgs/Float64, the LQ controller's u
DYNAMIC_COMMAND = "dynamic/command"  # std_msgs/Float64, the dynamic controller's u
DRIVER_STATUS = "driver/status"  # std_msgs/String, ok | not homed | estop: why | disconnected: why
DRIVER_EPOCH = "driver/epoch"  # builtin_interfaces/Time, the stamp of the run's start (latched; lockstep: 0)
DIAGNOSTICS = "diagnostics"  # diagnostic_msgs/DiagnosticArray, every node once a second
#: Every node's log lines (rcl_interfaces/Log): an absolute name, never in a namespace; recorded, not the graph's
ROSOUT = "/rosout"
ROSOUT_TYPE = "rcl_interfaces/msg/Log"

TYPES = {
    JOINT_STATES: "sensor_msgs/msg/JointState",
    STATE_ESTIMATE: "sensor_msgs/msg/JointState",
    COMMAND: "std_msgs/msg/Float64",
    COMMAND_STAMPED: "sensor_msgs/msg/JointState",
    REFERENCE: "std_msgs/msg/Float64",
    SETPOINT: "std_msgs/msg/Float64",
    MODE: "std_msgs/msg/String",
    MODE_ID: "std_msgs/msg/UInt8",
    GROUND_TRUTH: "sensor_msgs/msg/JointState",
    LQR_COMMAND: "std_msgs/msg/Float64",
    DYNAMIC_COMMAND: "std_msgs/msg/Float64",
    DRIVER_STATUS: "std_msgs/msg/String",
    DRIVER_EPOCH: "builtin_interfaces/msg/Time",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
}

#: Topics whose last message reaches late joiners (transient local).
LATCHED = (MODE, MODE_ID, SETPOINT, DRIVER_STATUS, DRIVER_EPOCH)

#: The number of each mode on ``supervisor/mode_id`` (the first word of ``supervisor/mode``), in
#: the order a run goes through them; msg_docs/topics.md lists them. 255: a text that is no mode.
MODE_IDS = {"idle": 0, "swingup": 1, "catch": 2, "balance": 3, "fallen": 4, "fault": 5}
UNKNOWN_MODE_ID = 255


def mode_id(mode_text: str) -> int:
    """The ``supervisor/mode_id`` number of a ``supervisor/mode`` text ("balance lqr" -> 3)."""
    words = mode_text.split(maxsplit=1)
    return MODE_IDS.get(words[0], UNKNOWN_MODE_ID) if words else UNKNOWN_MODE_ID


#: How often the mode (and the supervisor's reference) is repeated when it does not change [s].
MODE_REPEAT_PERIOD = 1.0
