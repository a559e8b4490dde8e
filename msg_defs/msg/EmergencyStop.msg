# An emergency stop input (an operator panel, a tool, a test) on the latched topic
# /brake/emergency_stop (reliable, transient local: a valve side that starts later still
# sees a pressed input). Every valve side applies its stop state within one control
# period when an input is pressed and stays stopped (and disarmed) until its reset
# service, which it refuses while any input is still pressed. Releasing does not reset.
std_msgs/Header header
string source     # the input's name: each source is pressed or released on its own
bool pressed      # true: stop; false: released
string reason     # free text, shown in the valve side's diagnostics
