# Command to the electro-pneumatic proportional valve (paper section 2.2).
# Fields are only ever appended; consumers must not rely on field order.
uint8 MODE_NORMAL = 0   # solenoids follow supply_duty and exhaust_duty
uint8 MODE_HOLD = 1     # the valve side holds the chamber pressure it had when the hold began
uint8 MODE_VENT = 2     # exhaust solenoid open, supply solenoid closed (the brake releases)
std_msgs/Header header  # stamp: time of the pressure sample this command answers
uint64 sequence         # per-sender counter, +1 per command
float64 u               # controller output, dimensionless, accepted range [-1, 1]
float64 supply_duty     # supply solenoid PWM duty [0, 1], from u by the PWM rule
float64 exhaust_duty    # exhaust solenoid PWM duty [0, 1]
uint8 mode              # MODE_*
string controller       # name of the controller that sent it (pid, gs_mpc, prbs, ...)
