"""The `sitl` command: the composition root that builds the world, firmware and links."""
