"""ISA (ICAO standard atmosphere) troposphere: pressure, temperature, density vs altitude.

Valid from -5000 m to 11000 m (the tropopause); altitudes are geopotential metres
AMSL (the few-metre difference from geometric altitude is ignored). SI units.
"""

from __future__ import annotations

SEA_LEVEL_PRESSURE_PA = 101325.0
SEA_LEVEL_TEMPERATURE_K = 288.15
LAPSE_RATE_K_M = 0.0065
GAS_CONSTANT_J_KG_K = 287.05287  # specific gas constant of dry air
G0_M_S2 = 9.80665
KELVIN_AT_0_C = 273.15

MIN_ALT_M = -5000.0
MAX_ALT_M = 11000.0  # tropopause

_EXPONENT = G0_M_S2 / (GAS_CONSTANT_J_KG_K * LAPSE_RATE_K_M)  # ~5.25588


def isa(alt_amsl_m: float) -> tuple[float, float, float]:
    """(pressure_pa, temperature_k, density_kg_m3) at a geopotential altitude AMSL (m).

    T = T0 - L h, p = p0 (T / T0)^(g0 / (R L)), rho = p / (R T).
    Raises ValueError outside [-5000, 11000] m.
    """
    if not MIN_ALT_M <= alt_amsl_m <= MAX_ALT_M:
        raise ValueError(f"ISA troposphere model valid for {MIN_ALT_M:g}..{MAX_ALT_M:g} m, got {alt_amsl_m!r}")
    t = SEA_LEVEL_TEMPERATURE_K - LAPSE_RATE_K_M * alt_amsl_m
    p = SEA_LEVEL_PRESSURE_PA * (t / SEA_LEVEL_TEMPERATURE_K) ** _EXPONENT
    return p, t, p / (GAS_CONSTANT_J_KG_K * t)


def isa_temperature_k(alt_amsl_m: float) -> float:
    """ISA temperature (K) at a geopotential altitude AMSL (m), T0 - L h, same range as isa."""
    if not MIN_ALT_M <= alt_amsl_m <= MAX_ALT_M:
        raise ValueError(f"ISA troposphere model valid for {MIN_ALT_M:g}..{MAX_ALT_M:g} m, got {alt_amsl_m!r}")
    return SEA_LEVEL_TEMPERATURE_K - LAPSE_RATE_K_M * alt_amsl_m


_MIN_PRESSURE_PA = isa(MAX_ALT_M)[0]
_MAX_PRESSURE_PA = isa(MIN_ALT_M)[0]


def pressure_altitude_m(pressure_pa: float) -> float:
    """ISA altitude AMSL (m) at which the static pressure is pressure_pa (Pa); inverse of isa.

    h = T0 / L (1 - (p / p0)^(R L / g0)). Raises ValueError for pressures outside the
    model's altitude range (or non-finite).
    """
    if not _MIN_PRESSURE_PA <= pressure_pa <= _MAX_PRESSURE_PA:
        raise ValueError(
            f"pressure {pressure_pa!r} Pa outside the ISA troposphere range "
            f"{_MIN_PRESSURE_PA:.1f}..{_MAX_PRESSURE_PA:.1f} Pa"
        )
    return (
        SEA_LEVEL_TEMPERATURE_K
        / LAPSE_RATE_K_M
        * (1.0 - float((pressure_pa / SEA_LEVEL_PRESSURE_PA) ** (1.0 / _EXPONENT)))
    )
