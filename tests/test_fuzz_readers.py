"""Hypothesis over every reader and gt.txt: truncation, bit flips, inflated length/size fields and random bytes
after a valid head never escape as anything but a VegetrackError, allocate nothing past a memory cap, and
finish each in bounded time. The long campaign is ``python -m analysis.fuzz`` (docs/BENCHMARKS.md)."""

from __future__ import annotations

import resource
import signal
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analysis.fuzz import _drive_of, build_seeds, exercise

NAMES = ("folder-jpg", "folder-png", "gt", "mcap-lz4", "mcap-none", "mcap-raw", "mcap-zstd", "ros1-bz2", "ros1-lz4",
         "ros1-none", "ros2-db3")  # fmt: skip
CASE_S = 5.0
CAP_MB = 768


@pytest.fixture(scope="module")
def seeds(tmp_path_factory) -> dict[str, tuple[Path, bytes]]:
    found = build_seeds(tmp_path_factory.mktemp("fuzz"))
    assert sorted(found) == sorted(NAMES)
    return {name: (p, p.read_bytes()) for name, p in found.items()}


@pytest.fixture(scope="module")
def capped():
    """Address space capped at CAP_MB over what the test process holds now (restored afterwards)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    with open("/proc/self/statm") as fh:
        vm = int(fh.read().split()[0]) * resource.getpagesize()
    resource.setrlimit(resource.RLIMIT_AS, (vm + (CAP_MB << 20), hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


@st.composite
def mutations(draw, data: bytes) -> bytes:
    n = len(data)
    kind = draw(st.sampled_from(("truncate", "bitflip", "inflate", "garbage_tail")))
    if kind == "truncate":
        return data[: draw(st.integers(0, n - 1))]
    b = bytearray(data)
    if kind == "bitflip":
        for at, bit in draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, 7)), min_size=1, max_size=8)):
            b[at] ^= 1 << bit
        return bytes(b)
    if kind == "inflate":
        width = draw(st.sampled_from((4, 8)))
        at = draw(st.integers(0, n - width))
        value = draw(st.sampled_from((0xFFFFFFFF, 0x7FFFFFFF, 1 << 30, 60000 * 60000, 1 << 33)))
        order = draw(st.sampled_from(("little", "big")))
        b[at : at + width] = (value % (1 << (8 * width))).to_bytes(width, order)
        return bytes(b)
    keep = draw(st.integers(min(n, 16), n))
    return bytes(b[:keep]) + draw(st.binary(min_size=1, max_size=1024))


def _timeout(_sig, _frame):
    raise TimeoutError(f"a case took over {CASE_S} s")


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=50, deadline=None, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
          HealthCheck.too_slow, HealthCheck.data_too_large])  # fmt: skip
@given(data=st.data())
def test_mutated_files_never_escape(seeds, capped, name, data):
    path, original = seeds[name]
    mutated = data.draw(mutations(original), label="mutated")
    path.write_bytes(mutated)
    old = signal.signal(signal.SIGALRM, _timeout)
    signal.setitimer(signal.ITIMER_REAL, CASE_S)
    try:
        exercise(_drive_of(path, name))  # "ok" or a VegetrackError class name; anything else fails the test
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        path.write_bytes(original)
