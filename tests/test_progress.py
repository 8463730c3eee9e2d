"""The run monitor (planners.progress): live-lock cycles, stalls and stop reasons."""

from __future__ import annotations

import numpy as np
import pytest

from planners.progress import PUBLISHED, STOP_KINDS, RunMonitor, WatchParams, stop_kind, stop_reason


def _centres(x: float) -> np.ndarray:
    return np.array([[x, 0.0], [x + 2.0, 0.0]])


def test_a_state_seen_three_times_closes_a_cycle_with_its_period():
    mon = RunMonitor(WatchParams(revisits=3, livelock="escapes"), goal=np.array([100.0, 0.0]))
    states = [b"a", b"b", b"c", b"a", b"b", b"c", b"a"]
    events = [mon.observe(k, _centres(0.0), i + 1) for i, k in enumerate(states)]
    assert all(e is None for e in events[:-1])
    cyc = events[-1]
    assert cyc is not None and cyc.at_move == 7 and cyc.period == 3 and cyc.since == 1
    # counting starts afresh: the same states need three more visits
    assert [mon.observe(k, _centres(0.0), 8 + i) for i, k in enumerate(states[:6])] == [None] * 6
    assert mon.stats()["livelock_cycles"] == 1 and mon.stats()["cycle_periods"] == [3]


def test_stall_needs_a_real_gain_and_restarts_on_progress():
    mon = RunMonitor(WatchParams(stall_moves=10, min_gain_R=0.5), goal=np.array([0.0, 0.0]))
    x = 20.0
    for i in range(1, 10):  # creeping closer by 0.04 R per move: not progress
        x -= 0.04
        mon.observe(bytes([i]), _centres(x), i)
    assert not mon.stalled(9)  # the clock started at move 1
    mon.observe(b"z", _centres(x), 10)
    assert mon.stalled(11)
    assert mon.stall_reason(11).startswith("no progress:")
    mon.observe(b"y", _centres(x - 1.0), 11)  # a real gain restarts the clock
    assert not mon.stalled(15) and mon.progressed_since(10) and not mon.progressed_since(11)


def test_escapes_are_limited_and_published_never_acts():
    mon = RunMonitor(WatchParams(max_escapes=2, livelock="escapes"), goal=np.zeros(2))
    assert mon.escape_allowed() and mon.escape_allowed() and not mon.escape_allowed()
    assert not PUBLISHED.break_cycles and PUBLISHED.stall_moves == 0
    assert not RunMonitor(PUBLISHED, goal=np.zeros(2)).stalled(10**6)
    with pytest.raises(ValueError):
        WatchParams(revisits=1)


def test_stop_reasons_are_one_line_with_a_kind():
    for kind in STOP_KINDS:
        text = stop_reason(kind, "why")
        assert stop_kind(text) == kind and "\n" not in text
    assert stop_kind(None) == "converged" and stop_kind("something else") == "other"
    with pytest.raises(ValueError):
        stop_reason("tired", "x")


def test_tabu_mode_keeps_counts_makes_the_state_tabu_and_has_no_escape_budget():
    mon = RunMonitor(WatchParams(revisits=3, max_escapes=0), goal=np.array([100.0, 0.0]))
    states = [b"a", b"b", b"a", b"b", b"a"]
    xs = [0.0, 1.0, 0.0, 1.0, 0.0]
    events = [mon.observe(k, _centres(x), i + 1) for i, (k, x) in enumerate(zip(states, xs, strict=True))]
    assert events[-1] is not None and all(e is None for e in events[:-1])
    assert mon.is_tabu(_centres(0.0)) and not mon.is_tabu(_centres(1.0))
    assert mon.visits[b"a"] == 3  # not reset: the bound on visits holds for the whole run
    assert mon.escape_allowed() and mon.escape_allowed()  # no budget of escapes
    assert stop_kind(mon.time_reason(5, 1.0)) == "time limit"
    assert not RunMonitor(PUBLISHED, goal=np.zeros(2)).out_of_time()
    with pytest.raises(ValueError):
        WatchParams(livelock="hope")


def test_aspiration_passes_of_a_tabu_state_report_no_new_cycle_and_wear_it_out():
    """Issue 33: a tabu state entered again (by an aspiration escape) closes no new cycle; once
    visited ``visit_bound`` = revisits + aspiration times it is worn out (never entered again)."""
    watch = WatchParams(revisits=3, aspiration=2)
    assert watch.visit_bound == 5 and WatchParams(livelock="escapes").visit_bound == 3
    mon = RunMonitor(watch, goal=np.array([100.0, 0.0]))
    for i, (k, x) in enumerate(zip([b"a", b"b", b"a", b"b", b"a"], [0.0, 1.0, 0.0, 1.0, 0.0], strict=True)):
        mon.observe(k, _centres(x), i + 1)
    assert len(mon.cycles) == 1 and not mon.worn_out()
    assert mon.observe(b"a", _centres(0.0), 6) is None  # a pass through the tabu state: no cycle
    assert not mon.worn_out()
    assert mon.observe(b"a", _centres(0.0), 7) is None
    assert len(mon.cycles) == 1 and len(mon.worn_out()) == 1
    with pytest.raises(ValueError):
        WatchParams(aspiration=-1)
