"""The pytest plugin: a user's own tests fly a simulated vehicle through the `sitl_vehicle`
fixture and the `sitl` marker (docs/pytest_plugin.md). Installed with the package as the
pytest11 entry point `sitl`; nothing else imports it."""
