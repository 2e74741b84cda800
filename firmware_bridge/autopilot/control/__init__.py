"""The multicopter control cascade (PX4 mc_pos_control -> mc_att_control -> mc_rate_control -> control_allocator)."""
