import dataclasses

import pytest

from sitl.airframe import Airframe


@pytest.fixture
def x500() -> Airframe:
    return Airframe.load("x500")


def without_drag(af: Airframe) -> Airframe:
    """The airframe with every drag term off (the seeds' models have none)."""
    return dataclasses.replace(
        af, drag_linear_n_s_m=(0.0, 0.0, 0.0), drag_quadratic_n_s2_m2=(0.0, 0.0, 0.0), rotor_drag_n_s_m_rad=0.0
    )
