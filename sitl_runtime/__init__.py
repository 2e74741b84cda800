"""The composition root: builds a run's vehicles (world, firmware, links, logs, fault
injection) from one RunOptions and drives them with sitl.loop.run_loop. Every entry point
(`sitl run`, the scenario runner, the campaign workers, the firmware bridges) comes here;
the command line (sitl_cli) only parses arguments into RunOptions.
"""
