# `airbrake bench --bench sim` (the default): the valve is the simulator, plant_sim, in
# lockstep or realtime. Read by airbrake_ros.runner.can_bench (section airbrake_bench: the bench
# process's own node name); the nodes ignore it.
airbrake_bench:
  ros__parameters:
    valve: sim
