"""`sitl run --speed X` scales the link-loss timeouts' defaults by X, as PX4's rcS does for
PX4_SIM_SPEED_FACTOR; a value saved in the state dir is the user's and is kept."""

from __future__ import annotations

from sitl_runtime.builtin import BuiltinVehicle, build_vehicle
from sitl_runtime.options import RunOptions


def _vehicle(tmp_path, speed, state_dir=None) -> BuiltinVehicle:
    opts = RunOptions(
        speed=speed,
        scale_timeouts=True,
        gcs_bind_port=0,
        api_bind_port=0,
        gcs=("127.0.0.1", 9),
        api=("127.0.0.1", 9),
        state_dir=state_dir,
    )
    return build_vehicle(opts, 0)


def test_speed_factor_scales_the_link_loss_timeouts(tmp_path):
    v1, v5 = _vehicle(tmp_path, 1.0), _vehicle(tmp_path, 5.0)
    try:
        for name in ("COM_DL_LOSS_T", "COM_OF_LOSS_T"):
            assert v5.autopilot.param(name) == 5 * v1.autopilot.param(name), name
    finally:
        v1.close(), v5.close()


def test_a_saved_timeout_is_kept_at_any_speed(tmp_path):
    v = _vehicle(tmp_path, 1.0, tmp_path / "state")
    assert v.autopilot.params.set("COM_DL_LOSS_T", 7).value == 7
    v.close()
    again = _vehicle(tmp_path, 5.0, tmp_path / "state")
    try:
        assert again.autopilot.param("COM_DL_LOSS_T") == 7
    finally:
        again.close()
