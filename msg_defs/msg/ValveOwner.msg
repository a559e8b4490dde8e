# The valve side's command owner, on the latched topic /brake/valve_owner (reliable,
# transient local) at every change of owner or arming. The valve side applies the
# ValveCommands of `owner` alone (ValveCommand.controller); an incoming owner starts
# bumplessly from the measured pressure and the last applied command given here.
std_msgs/Header header
string owner                    # empty: no owner, nothing is applied
string previous_owner
bool armed
float64 measured_pressure_pa    # absolute chamber pressure when the owner changed
bool has_applied_command        # false: nothing applied yet (the last_applied_* are 0)
float64 last_applied_u
uint64 last_applied_sequence
string last_applied_controller
