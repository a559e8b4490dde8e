# What the controllers know of the CAN bench's loop (`airbrake bench --bench can`, and its
# offline twin `airbrake compare --suite S --twin-can-latency`): a command reaches the
# valve about 2 ms after the sample it answers (the CAN path's sample-to-command latency,
# median 2.1 ms, p99 4.8 ms, applied on the emulator's 1 ms grid: core/can/path_model.py),
# so the previous command still acts for the first 2 ms of every period. The GS-MPC's
# estimator and MPC predict with that delay (doc/mpc.md, section 12). Listed in
# bench_can.yaml's params_files: after the controllers' own files, before the user's.
# Both nodes must see the same model: the key is repeated in both sections.
kalman_estimator:
  ros__parameters:
    command_delay_s: 0.002
    command_delay_noise_s: 0.0009     # the latency's spread about it (log-normal, sigma 0.36,
                                      # on the 1 ms grid): the pilot's uncertainty at every
                                      # change of the duties
gs_mpc:
  ros__parameters:
    command_delay_s: 0.002
