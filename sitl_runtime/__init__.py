"""The composition root: builds a run's vehicles (world, firmware, links, logs, fault
injection) from one RunOptions and drives them with sitl.loop.run_loop. Every entry point
(`sitl run`, the scenario runner, the campaign workers, the benches) comes here; the command
line (sitl_cli) only parses arguments into RunOptions.

options   RunOptions, CONTROL_RATE_HZ, the speed-scaled link-loss timeouts
builtin   one vehicle of the built-in autopilot (build_vehicle) and the loop part of a process's vehicles
lockstep  a client in the vehicles' simulated time as a loop part (the scenario runner's ground station)
root      `sitl run`: the parts of a RunOptions on run_loop, signals, duration, dispatch on opts.firmware
processes many vehicles at a speed factor over worker processes
ports     what each local port is for, and how to pick others when one is taken (docs/running.md §2)
"""
