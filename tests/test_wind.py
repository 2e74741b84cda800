"""Wind: steady vector, 1-cosine gusts, low-altitude Dryden-style turbulence."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from sitl.wind import (
    KNOT_M_S,
    DrydenParameters,
    Gust,
    WindConfig,
    WindModel,
    dryden_low_altitude,
)

ALT_M = 10.0
V_M_S = 20.0
DT_S = 0.1  # V dt = 2 m: L_w / (V dt) = 5 steps, L_u / (V dt) ~ 34 steps
N_SAMPLES = 200_000


def model(config: WindConfig, seed: int = 1) -> WindModel:
    return WindModel(config, np.random.default_rng(seed))


def run(m: WindModel, n: int, dt_s: float = DT_S, alt_m: float = ALT_M, v_m_s: float = V_M_S) -> np.ndarray:
    return np.array([m.sample(i * dt_s, dt_s, alt_m, v_m_s) for i in range(n)])


@pytest.fixture(scope="module")
def moderate_run() -> np.ndarray:
    return run(model(WindConfig(turbulence="moderate"), seed=42), N_SAMPLES)


def autocorrelation(x: np.ndarray, lag: int) -> float:
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


# --- steady and gusts ---------------------------------------------------------------


def test_steady_only_is_exact():
    steady = (3.25, -1.5, 0.125)
    m = model(WindConfig(steady_ned_m_s=steady))
    for i in range(100):
        assert m.sample(i * 0.01, 0.01, 5.0 + i, 3.0) == steady


def test_gust_profile_sums_with_steady():
    steady = (1.0, 2.0, 0.0)
    peak = (4.0, -2.0, 1.0)
    gust = Gust(start_s=2.0, duration_s=4.0, peak_ned_m_s=peak)
    m = model(WindConfig(steady_ned_m_s=steady, gusts=(gust,)))

    def at(t):
        return m.sample(t, 0.01, 10.0, 0.0)

    assert at(0.0) == steady
    assert at(1.999) == steady
    assert at(2.0) == pytest.approx(steady, abs=1e-12)
    mid = at(4.0)
    assert mid == pytest.approx(tuple(s + p for s, p in zip(steady, peak)), abs=1e-12)
    quarter = at(3.0)  # 1 - cos(pi / 2) = 1: half the peak
    assert quarter == pytest.approx(tuple(s + p / 2 for s, p in zip(steady, peak)), abs=1e-12)
    assert at(6.0) == pytest.approx(steady, abs=1e-12)
    assert at(6.001) == steady
    assert at(100.0) == steady
    assert gust.at(4.0) == pytest.approx(peak, abs=1e-12)
    assert gust.at(7.0) == (0.0, 0.0, 0.0)


def test_overlapping_gusts_add():
    g1 = Gust(0.0, 2.0, (1.0, 0.0, 0.0))
    g2 = Gust(0.5, 1.0, (0.0, 0.0, -3.0))
    m = model(WindConfig(gusts=(g1, g2)))
    assert m.sample(1.0, 0.01, 10.0, 0.0) == pytest.approx((1.0, 0.0, -3.0), abs=1e-12)


# --- turbulence statistics ----------------------------------------------------------


def test_dryden_parameters_moderate_10m():
    p = dryden_low_altitude(30 * KNOT_M_S, 10.0)
    h_ft = 10.0 / 0.3048
    k = 0.177 + 0.000823 * h_ft
    assert p.sigma_w_m_s == pytest.approx(0.1 * 30 * 0.514444, rel=1e-5)
    assert p.sigma_u_m_s == p.sigma_v_m_s == pytest.approx(p.sigma_w_m_s / k**0.4)
    assert p.length_w_m == pytest.approx(10.0)
    assert p.length_u_m == p.length_v_m == pytest.approx(h_ft / k**1.2 * 0.3048)
    # Hand-checked values.
    assert p.sigma_w_m_s == pytest.approx(1.5433, abs=1e-3)
    assert p.sigma_u_m_s == pytest.approx(2.915, abs=2e-3)
    assert p.length_u_m == pytest.approx(67.3, abs=0.1)


def test_dryden_altitude_clamp():
    w20 = 10.0

    def values(p):
        return pytest.approx(list(vars(p).values()), rel=1e-12)

    assert list(vars(dryden_low_altitude(w20, -5.0)).values()) == values(dryden_low_altitude(w20, 10.0 * 0.3048))
    top = dryden_low_altitude(w20, 5000.0)
    assert list(vars(top).values()) == values(dryden_low_altitude(w20, 1000.0 * 0.3048))
    # At 1000 ft the factor 0.177 + 0.823 = 1: isotropic, L = h.
    assert top.sigma_u_m_s == pytest.approx(top.sigma_w_m_s)
    assert top.length_u_m == pytest.approx(top.length_w_m) == pytest.approx(304.8)


def test_turbulence_stationary_std(moderate_run):
    p = dryden_low_altitude(WindConfig(turbulence="moderate").w20_m_s, ALT_M)
    std = moderate_run.std(axis=0)
    # Zero steady wind: u along north, v east, w down.
    expected = (p.sigma_u_m_s, p.sigma_v_m_s, p.sigma_w_m_s)
    for got, want in zip(std, expected):
        assert got == pytest.approx(want, rel=0.10)
    assert np.abs(moderate_run.mean(axis=0)).max() < 0.15 * p.sigma_u_m_s


def test_turbulence_correlation_time(moderate_run):
    p = dryden_low_altitude(WindConfig(turbulence="moderate").w20_m_s, ALT_M)
    lengths = (p.length_u_m, p.length_v_m, p.length_w_m)
    for axis, length_m in enumerate(lengths):
        lag = round(length_m / (V_M_S * DT_S))
        rho = autocorrelation(moderate_run[:, axis], lag)
        assert rho == pytest.approx(math.exp(-1.0), abs=0.1), (axis, lag, rho)
    # Components are independent.
    c = np.corrcoef(moderate_run.T)
    assert np.abs(c[np.triu_indices(3, 1)]).max() < 0.1


def test_numeric_w20_matches_level():
    a = run(model(WindConfig(turbulence="severe"), seed=3), 50)
    b = run(model(WindConfig(turbulence=45 * KNOT_M_S), seed=3), 50)
    assert np.array_equal(a, b)


def test_turbulence_along_mean_wind_direction():
    """u along the steady wind's horizontal direction, v to its right, w down."""
    still = run(model(WindConfig(turbulence="light"), seed=9), 300)
    east = (0.0, 5.0, 0.5)
    blowing_east = run(model(WindConfig(steady_ned_m_s=east, turbulence="light"), seed=9), 300)
    turb = blowing_east - np.array(east)
    assert np.allclose(turb[:, 0], -still[:, 1])  # north = -v
    assert np.allclose(turb[:, 1], still[:, 0])  # east = u
    assert np.allclose(turb[:, 2], still[:, 2])


def test_hover_still_evolves_as_1_m_s():
    hover = run(model(WindConfig(turbulence="moderate"), seed=5), 200, dt_s=0.01, v_m_s=0.0)
    slow = run(model(WindConfig(turbulence="moderate"), seed=5), 200, dt_s=0.01, v_m_s=1.0)
    assert np.array_equal(hover, slow)
    assert np.all(np.diff(hover, axis=0) != 0.0)


def test_zero_dt_reads_without_advancing():
    gen = np.random.default_rng(0)
    m = WindModel(WindConfig(turbulence="light"), gen)
    first = m.sample(0.0, 0.0, 10.0, 5.0)
    state = gen.bit_generator.state
    assert m.sample(0.0, 0.0, 10.0, 5.0) == first
    assert gen.bit_generator.state == state


# --- determinism and random draws ---------------------------------------------------


def test_same_seed_identical_different_seed_differs():
    cfg = WindConfig(steady_ned_m_s=(2.0, 1.0, 0.0), turbulence="moderate", gusts=(Gust(1.0, 2.0, (1.0, 1.0, 0.0)),))
    n = 2500  # crosses block refills
    ma, mb, mc = model(cfg, 7), model(cfg, 7), model(cfg, 8)
    a = [ma.sample(i * 0.01, 0.01, 5.0 + 0.01 * i, 3.0) for i in range(n)]
    b = [mb.sample(i * 0.01, 0.01, 5.0 + 0.01 * i, 3.0) for i in range(n)]
    c = [mc.sample(i * 0.01, 0.01, 5.0 + 0.01 * i, 3.0) for i in range(n)]
    assert a == b
    assert a != c
    assert all(x != y for x, y in zip(a, c))


@pytest.mark.parametrize("turbulence", ["none", 0.0, 0])
def test_no_turbulence_draws_nothing(turbulence):
    gen = np.random.default_rng(123)
    state = gen.bit_generator.state
    m = WindModel(
        WindConfig(steady_ned_m_s=(1.0, 0.0, 0.0), turbulence=turbulence, gusts=(Gust(0.0, 1.0, (0.0, 1.0, 0.0)),)), gen
    )
    for i in range(5000):
        m.sample(i * 0.01, 0.01, 10.0, 3.0)
    assert gen.bit_generator.state == state


# --- validation ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(steady_ned_m_s=(1.0, float("nan"), 0.0)), "steady_ned_m_s"),
        (dict(steady_ned_m_s=(1.0, 2.0)), "steady_ned_m_s"),
        (dict(steady_ned_m_s=5.0), "steady_ned_m_s"),
        (dict(steady_ned_m_s=("1", 0.0, 0.0)), "steady_ned_m_s"),
        (dict(turbulence="extreme"), "turbulence"),
        (dict(turbulence="Moderate"), "turbulence"),
        (dict(turbulence=-1.0), "turbulence"),
        (dict(turbulence=float("inf")), "turbulence"),
        (dict(turbulence=True), "turbulence"),
        (dict(gusts=("gust",)), "gusts"),
        (dict(gusts=5), "gusts"),
    ],
)
def test_bad_wind_config_names_field(kwargs, field):
    with pytest.raises(ValueError, match=f"WindConfig.{field}"):
        WindConfig(**kwargs)


@pytest.mark.parametrize(
    "args, field",
    [
        ((0.0, 0.0, (1.0, 0.0, 0.0)), "duration_s"),
        ((0.0, -1.0, (1.0, 0.0, 0.0)), "duration_s"),
        ((0.0, float("nan"), (1.0, 0.0, 0.0)), "duration_s"),
        ((float("inf"), 1.0, (1.0, 0.0, 0.0)), "start_s"),
        ((0.0, 1.0, (1.0, 0.0, float("inf"))), "peak_ned_m_s"),
        ((0.0, 1.0, (1.0, 0.0)), "peak_ned_m_s"),
    ],
)
def test_bad_gust_names_field(args, field):
    with pytest.raises(ValueError, match=f"Gust.{field}"):
        Gust(*args)


def test_config_normalises_sequences():
    cfg = WindConfig(steady_ned_m_s=[1, 2, 3], gusts=[Gust(0, 1, [0, 0, 1])])
    assert cfg.steady_ned_m_s == (1.0, 2.0, 3.0)
    assert isinstance(cfg.gusts, tuple)
    assert cfg.gusts[0].peak_ned_m_s == (0.0, 0.0, 1.0)
    assert WindConfig(turbulence="none").w20_m_s == 0.0
    assert WindConfig(turbulence="light").w20_m_s == pytest.approx(15 * 0.514444, rel=1e-5)
    hash(cfg)


@pytest.mark.parametrize(
    "args",
    [(0.0, -0.01, 10.0, 1.0), (0.0, 0.01, 10.0, -1.0), (0.0, 0.01, float("nan"), 1.0), (0.0, float("nan"), 10.0, 1.0)],
)
def test_bad_sample_arguments(args):
    m = model(WindConfig(turbulence="light"))
    with pytest.raises(ValueError, match="WindModel.sample"):
        m.sample(*args)


def test_sample_cost_report():
    """Prints microseconds per sample() call; no assertion on time."""
    n = 20_000
    for label, cfg in [
        ("none", WindConfig(steady_ned_m_s=(3.0, 1.0, 0.0))),
        ("moderate", WindConfig(steady_ned_m_s=(3.0, 1.0, 0.0), turbulence="moderate")),
        (
            "moderate+2 gusts",
            WindConfig(
                steady_ned_m_s=(3.0, 1.0, 0.0),
                turbulence="moderate",
                gusts=(Gust(1.0, 2.0, (1.0, 0.0, 0.0)), Gust(50.0, 2.0, (0.0, 1.0, 0.0))),
            ),
        ),
    ]:
        m = model(cfg)
        sample = m.sample
        t0 = time.perf_counter()
        for i in range(n):
            sample(i * 0.01, 0.01, 10.0, 4.0)
        us = (time.perf_counter() - t0) / n * 1e6
        print(f"WindModel.sample [{label}]: {us:.2f} us/call")
    assert isinstance(dryden_low_altitude(1.0, 10.0), DrydenParameters)
