# What the controllers know of the CAN bench's loop (`airbrake bench --bench can`, and its
# offline twin `airbrake compare --suite S --twin-can-latency`): a command reaches the
# valve about 2 ms after the sample it answers (the CAN path's sample-to-command latency,
# median 2.1 ms, p99 4.8 ms, applied on the emulator's 1 ms grid: core/can/path_model.py),
# so the previous command still acts for the first 2 ms of every period, and its spread
# makes every command's length uncertain by about a millisecond. The GS-MPC's estimator
# and MPC predict with that delay and that spread; the PID trims its holds sooner
# (doc/mpc.md, section 12). Listed in bench_can.yaml's params_files: after the
# controllers' own files, before the user's; the twin loads it first, then the
# controller's own file. Both GS-MPC nodes must see the same delay: it is in both sections.
kalman_estimator:
  ros__parameters:
    command_delay_s: 0.002
    command_delay_noise_s: 0.0009     # the latency's spread about it (log-normal, sigma 0.36,
                                      # on the 1 ms grid): the pilot's uncertainty at every
                                      # change of the duties
gs_mpc:
  ros__parameters:
    command_delay_s: 0.002
    command_delay_noise_s: 0.0009     # the same spread: on an approach the plans change the
                                      # duties less, the variance of the pilot error a
                                      # change may leave costs as timing_weight (100)
                                      # samples of error (doc/mpc.md, 12.9)
# The PID keeps its lockstep tuning on the CAN bench: hold_settle_s 0.12 (doc/mpc.md 12)
# made its charges overshoot 5-6 % through CAN where the simulator's PID overshoots 1 %,
# and the CAN swap test compares the two loops with the same controller.
