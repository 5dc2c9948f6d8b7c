"""match_commands: sprayer commands to planned sprays, on hand-made times, nozzles and doses."""

from __future__ import annotations

import numpy as np

from analysis.audit import AuditConfig, count_categories, match_commands

S = 1e9  # ns per second


def test_doubles_misses_boundaries_and_strays():
    # planned: A t=1.00 n1 dose 1.0; B t=1.30 n2 dose 2.0 (missed by the sprayer); C t=2.00 n0 dose 1.5
    ev_t = np.array([1.00, 1.30, 2.00]) * S
    ev_noz = np.array([1, 2, 0])
    ev_dose = np.array([1.0, 2.0, 1.5])
    # commands: A, A again 0.3 s later (double), C on the neighbouring nozzle, and a stray at 5 s
    c_t = np.array([1.02, 1.32, 2.03, 5.0]) * S
    c_noz = np.array([1, 1, 1, 3])
    c_dose = np.array([1.0, 1.0, 1.5, 1.0])
    m = match_commands(c_t, c_noz, c_dose, ev_t, ev_noz, ev_dose, AuditConfig())
    # the second A shot is close in time to B (neighbouring nozzle) but its dose says A: a repeat of A
    assert m.tolist() == [0, 0, 2, -1]
    per_event = np.bincount(m[m >= 0], minlength=3)
    assert per_event.tolist() == [2, 0, 1]


def test_nothing_to_match():
    cfg = AuditConfig()
    assert (
        match_commands(np.zeros(0), np.zeros(0, int), np.zeros(0), np.ones(2), np.ones(2, int), np.ones(2), cfg).size
        == 0
    )
    assert match_commands(
        np.ones(2), np.ones(2, int), np.ones(2), np.zeros(0), np.zeros(0, int), np.zeros(0), cfg
    ).tolist() == [-1, -1]


def test_count_categories():
    c = count_categories({1: 1, 2: 2, 3: 3}, [1, 2, 3, 4])
    assert (c["sprayed_exactly_once"], c["sprayed_twice"], c["sprayed_more_than_once"], c["never_sprayed"]) == (
        1,
        1,
        2,
        1,
    )
    assert c["never_sprayed_ids"] == [4] and c["sprayed_more_than_once_ids"] == [2, 3]
