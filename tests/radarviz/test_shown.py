"""radarviz/shown.py: pacing playback on what each tab has shown."""

import threading

from radarviz.shown import ACTIVE_S, ShownTracker, lag


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_lag_counts_frames_drawn_after_the_shown_one():
    played = [5, 6, 7, 8]
    assert lag(played, 8) == 0 and lag(played, 7) == 1 and lag(played, 5) == 3
    assert lag(played, 42) == 4  # not drawn in this run at all
    assert lag([198, 199, 0, 1], 199) == 2  # the sequence wraps around


def test_no_tab_or_silent_tabs_are_not_waited_for():
    clock = Clock()
    tr = ShownTracker(clock=clock)
    assert tr.wait(lambda f: False, timeout=0.0)  # nobody acknowledged: never wait
    tr.record(1, 3)
    assert not tr.wait(lambda f: f >= 4, timeout=0.0)
    clock.t += ACTIVE_S + 0.1  # tab 1 went quiet (hidden, closed, script missing)
    assert tr.active() == {} and tr.wait(lambda f: f >= 4, timeout=0.0)


def test_wait_returns_when_every_active_tab_caught_up():
    tr = ShownTracker()
    tr.record(1, 3)
    tr.record(2, 2)
    done = []
    t = threading.Thread(target=lambda: done.append(tr.wait(lambda f: f >= 3, timeout=5.0)))
    t.start()
    tr.record(2, 3)
    t.join(5.0)
    assert done == [True]
    tr.forget(1)
    assert tr.active() == {2: 3}


def test_wait_gives_up_after_the_timeout():
    tr = ShownTracker()
    tr.record(1, 0)
    assert tr.wait(lambda f: f >= 1, timeout=0.05) is False


def test_tabs_shown_is_the_union_of_the_pages_and_none_until_one_says():
    tr = ShownTracker()
    calls = []
    tr.on_tabs(lambda: calls.append(1))
    assert tr.tabs_shown() is None  # no page said: every panel counts as shown
    tr.record_tabs(1, frozenset({"Layers"}))
    tr.record_tabs(2, frozenset({"Facts"}))
    assert tr.tabs_shown() == {"Layers", "Facts"} and len(calls) == 2
    tr.record_tabs(2, frozenset({"Facts"}))  # unchanged: no callback
    assert len(calls) == 2
    tr.forget(2)
    assert tr.tabs_shown() == {"Layers"} and len(calls) == 3
    tr.record_tabs(1, frozenset())  # nothing found selected: unknown again
    assert tr.tabs_shown() is None


def test_the_waiting_limits_are_the_trackers_own():
    clock = Clock()
    tr = ShownTracker(clock=clock, wait_s=0.0, active_s=10.0)
    tr.record(1, 3)
    clock.t += ACTIVE_S + 1.0  # silent longer than the default, within this tracker's active_s
    assert tr.active() == {1: 3} and tr.wait(lambda f: f >= 4) is False  # default timeout: wait_s
    clock.t += 10.0
    assert tr.active() == {} and tr.wait(lambda f: f >= 4) is True
