# The reference pressure of a scripted profile over the next samples (paper Eq. 9): the
# trajectory R(k+1) a model predictive controller tracks. Published by reference_generator
# with every reference sample, stamped like it.
std_msgs/Header header
float64 period_s               # spacing of the values (the controllers' sample time)
float64[] pressure_pa          # absolute: r(t + period), r(t + 2 period), ...
