"""ISA troposphere against standard table values."""

import pytest

from sitl.atmosphere import isa, pressure_altitude_m

# (altitude m, pressure Pa, temperature K, density kg/m^3), ISA tables
TABLE = [
    (0.0, 101325.0, 288.15, 1.2250),
    (500.0, 95461.0, 284.90, 1.1673),
    (1000.0, 89874.6, 281.65, 1.1117),
    (2000.0, 79495.2, 275.15, 1.0066),
    (5000.0, 54019.9, 255.65, 0.7361),
    (11000.0, 22632.1, 216.65, 0.3639),
    (-500.0, 107477.5, 291.40, 1.2849),
]


@pytest.mark.parametrize("alt, p, t, rho", TABLE)
def test_isa_table(alt, p, t, rho):
    pp, tt, rr = isa(alt)
    assert pp == pytest.approx(p, abs=0.6)
    assert tt == pytest.approx(t, abs=1e-9)
    assert rr == pytest.approx(rho, abs=2e-4)


def test_default_home_altitude():
    p, t, _ = isa(488.0)  # PX4 default home (95461 Pa is the 500 m value)
    assert p == pytest.approx(95598.3, abs=0.1)
    assert t == pytest.approx(284.978, abs=1e-9)


@pytest.mark.parametrize("alt", [-5000.0, -430.0, 0.0, 488.0, 1234.5, 8848.0, 11000.0])
def test_pressure_altitude_inverts_isa(alt):
    assert pressure_altitude_m(isa(alt)[0]) == pytest.approx(alt, abs=1e-8)


def test_sensitivity_near_ground():
    # about 12 Pa per metre near sea level
    assert isa(0.0)[0] - isa(1.0)[0] == pytest.approx(12.0, abs=0.1)


@pytest.mark.parametrize("alt", [11000.1, -5000.1, float("nan")])
def test_isa_out_of_range(alt):
    with pytest.raises(ValueError):
        isa(alt)


@pytest.mark.parametrize("p", [0.0, -1.0, 20000.0, 2e5, float("nan")])
def test_pressure_altitude_out_of_range(p):
    with pytest.raises(ValueError):
        pressure_altitude_m(p)


def test_isa_temperature_matches_isa():
    from sitl.atmosphere import isa_temperature_k

    for alt in (-100.0, 488.0, 9000.0):
        assert isa_temperature_k(alt) == isa(alt)[1]
    with pytest.raises(ValueError):
        isa_temperature_k(12000.0)
