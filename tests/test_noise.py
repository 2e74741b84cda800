"""Per-name reproducible noise streams."""

import numpy as np
import pytest

from sitl.noise import BLOCK_SIZE, RunRandom, name_key


def take(stream, n):
    return [stream() for _ in range(n)]


def test_same_seed_same_sequence():
    a = take(RunRandom(42).normal_stream("imu"), 3000)
    b = take(RunRandom(42).normal_stream("imu"), 3000)
    assert a == b
    assert all(type(x) is float for x in a)
    g1, g2 = RunRandom(42).generator("gps"), RunRandom(42).generator("gps")
    assert np.array_equal(g1.random(10), g2.random(10))


def test_different_names_and_seeds_differ():
    rr = RunRandom(42)
    assert take(rr.normal_stream("imu"), 10) != take(rr.normal_stream("mag"), 10)
    assert take(rr.normal_stream("imu"), 10) != take(RunRandom(43).normal_stream("imu"), 10)


def test_other_streams_do_not_disturb():
    rr = RunRandom(7)
    ref = take(RunRandom(7).normal_stream("baro"), 2 * BLOCK_SIZE + 5)
    s = rr.normal_stream("baro")
    got = take(s, 100)
    other = rr.normal_stream("wind")  # created mid-way, and drawn from
    take(other, 5000)
    rr.normal_stream("baro")  # another stream with the same name is independent too
    got += take(s, 2 * BLOCK_SIZE + 5 - 100)
    assert got == ref


def test_vec3_continues_the_sequence():
    ref = take(RunRandom(3).normal_stream("x"), 3 * BLOCK_SIZE)
    s = RunRandom(3).normal_stream("x")
    got = []
    while len(got) < 3 * BLOCK_SIZE:
        got += s.vec3() if len(got) % 2 == 0 else [s()]
    assert got[: 3 * BLOCK_SIZE] == ref


def test_stream_is_standard_normal():
    x = np.array(take(RunRandom(1).normal_stream("stats"), 20000))
    assert abs(x.mean()) < 0.03 and abs(x.std() - 1.0) < 0.03


def test_name_key_is_stable():
    assert name_key("imu") == 0x487BB9E4  # CRC-32, the same in every process


def test_seed_validation():
    for bad in (-1, 1.5, "1", True):
        with pytest.raises(ValueError):
            RunRandom(bad)
    with pytest.raises(ValueError):
        RunRandom(1).generator("")
