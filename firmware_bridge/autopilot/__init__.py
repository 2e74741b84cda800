"""The built-in autopilot: a PX4-style multicopter flight stack (estimator, controllers,
commander, navigator) behind sitl's Firmware interface."""
