"""sitl.loop.run_loop with small real parts: order on one clock, input before a tick, the ways
it ends, and a part as fast as possible never waiting on the wall clock."""

from __future__ import annotations

import socket
import threading
import time

from sitl.clock import Pacer
from sitl.loop import run_loop

PERIOD_US = 4000


class Ticker:
    """A part that advances every PERIOD_US of simulated time, writing (name, t) to a shared log;
    with a socket it records (name, "in", t, data) for each datagram taken in."""

    def __init__(
        self,
        name: str,
        pacer: Pacer,
        log: list,
        *,
        end_us: int | None = None,
        sock: socket.socket | None = None,
        period_us: int = PERIOD_US,
    ):
        self.name, self.pacer, self.log = name, pacer, log
        self.t_us, self.end_us, self.period_us = 0, end_us, period_us
        self.sockets = (sock,) if sock is not None else ()
        self.advances = 0

    @property
    def finished(self) -> bool:
        return self.end_us is not None and self.t_us >= self.end_us

    def due_us(self) -> int:
        return self.t_us

    def take_in(self, readable) -> None:
        for s in readable:
            data = s.recv(65535)
            self.log.append((self.name, "in", self.t_us, data, time.monotonic()))

    def advance(self) -> None:
        self.log.append((self.name, self.t_us))
        self.advances += 1
        self.t_us += self.period_us


def test_two_parts_on_one_pacer_advance_in_the_order_given():
    log: list = []
    pacer = Pacer(None)
    a = Ticker("a", pacer, log, end_us=5 * PERIOD_US)
    b = Ticker("b", pacer, log, end_us=5 * PERIOD_US)
    run_loop([b, a])
    assert log == [(name, t) for t in range(0, 5 * PERIOD_US, PERIOD_US) for name in ("b", "a")]


def test_the_part_due_first_goes_first_and_each_at_its_own_rate():
    log: list = []
    pacer = Pacer(None)
    slow = Ticker("slow", pacer, log, end_us=12_000, period_us=6000)
    fast = Ticker("fast", pacer, log, end_us=12_000, period_us=3000)
    run_loop([slow, fast])
    # ties go to the part given first
    assert log == [("slow", 0), ("fast", 0), ("fast", 3000), ("slow", 6000), ("fast", 6000), ("fast", 9000)]


def test_a_datagram_before_the_tick_is_due_is_taken_in_at_once():
    """At 1x, ticks are 4 ms apart on the wall clock; a datagram sent between two of them is
    handed to its part before the next tick (within a few ms of its sending, not at the tick)."""
    log: list = []
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.bind(("127.0.0.1", 0))
        rx.setblocking(False)
        period_us = 200_000  # 0.2 s between ticks at 1x: the datagram lands well inside one
        part = Ticker("v", Pacer(1.0), log, end_us=3 * period_us, sock=rx, period_us=period_us)
        sent: list[float] = []

        def send_later() -> None:
            time.sleep(0.3)  # between the ticks at 0.2 s and 0.4 s
            sent.append(time.monotonic())
            tx.sendto(b"hello", rx.getsockname())

        sender = threading.Thread(target=send_later)
        t0 = time.monotonic()
        sender.start()
        run_loop([part])
        sender.join()
        wall = time.monotonic() - t0
    finally:
        rx.close()
        tx.close()
    ins = [e for e in log if e[1] == "in"]
    assert len(ins) == 1 and ins[0][3] == b"hello"
    assert ins[0][2] == 2 * period_us, "taken in after the tick at 0.2 s and before the one at 0.4 s"
    assert ins[0][4] - sent[0] < 0.1, "taken in as it arrived, not at the next tick"
    assert [e for e in log if e[1] != "in"] == [("v", 0), ("v", period_us), ("v", 2 * period_us)]
    assert wall >= 0.39, "paced at 1x: the third tick is due 0.4 s after the first"


def test_should_stop_ends_it():
    log: list = []
    part = Ticker("a", Pacer(None), log)  # never finishes by itself
    run_loop([part], should_stop=lambda: part.advances >= 7)
    assert part.advances == 7


def test_it_ends_when_every_part_is_finished():
    log: list = []
    pacer = Pacer(None)
    short = Ticker("short", pacer, log, end_us=2 * PERIOD_US)
    long = Ticker("long", pacer, log, end_us=4 * PERIOD_US)
    run_loop([short, long])
    assert short.advances == 2 and long.advances == 4
    assert log[-2:] == [("long", 2 * PERIOD_US), ("long", 3 * PERIOD_US)]


def test_a_part_as_fast_as_possible_never_waits():
    """10 s of simulated time at 250 Hz with speed None: done in far less than 10 s of wall time,
    and no faster part on the wall clock holds it back."""
    log: list = []
    part = Ticker("a", Pacer(None), log, end_us=10_000_000)
    t0 = time.monotonic()
    run_loop([part])
    assert part.advances == 2500
    assert time.monotonic() - t0 < 2.0


def test_a_part_waiting_only_for_input_lets_the_stop_flag_end_the_loop():
    """due_us() None: nothing is due; the loop waits in select (idle_poll_s) and still sees should_stop."""

    class Idle:
        pacer = Pacer(1.0)
        sockets = ()
        finished = False

        def due_us(self):
            return None

        def take_in(self, readable):
            raise AssertionError("no sockets")

        def advance(self):
            raise AssertionError("never due")

    stop_at = time.monotonic() + 0.2
    t0 = time.monotonic()
    run_loop([Idle()], should_stop=lambda: time.monotonic() >= stop_at, idle_poll_s=0.01)
    assert 0.19 <= time.monotonic() - t0 < 1.0
