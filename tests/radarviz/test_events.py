"""radarviz.events: synchronous publish / subscribe, in subscription order; a failing handler is reported
and does not stop the others; unsubscribe is idempotent; changes during a delivery apply from the next one."""

from __future__ import annotations

import threading

from radarviz.events import LABEL_PICKED, SELECTION_CHANGED, Event, EventBus


def test_publish_reaches_every_subscriber_in_order_in_the_publishing_thread():
    bus = EventBus()
    got: list[tuple[str, object, str]] = []
    bus.subscribe(LABEL_PICKED, lambda key: got.append(("a", key, threading.current_thread().name)))
    bus.subscribe(LABEL_PICKED, lambda key: got.append(("b", key, threading.current_thread().name)))
    bus.subscribe(SELECTION_CHANGED, lambda rows: got.append(("other event", rows, "")))
    here = threading.current_thread().name
    assert bus.publish(LABEL_PICKED, "f1:b2") == 2
    assert got == [("a", "f1:b2", here), ("b", "f1:b2", here)]  # delivered before publish returned
    assert bus.publish(Event("nobody listens"), None) == 0


def test_unsubscribe_stops_delivery_and_is_idempotent():
    bus = EventBus()
    got: list[str] = []
    off = bus.subscribe(LABEL_PICKED, got.append)
    assert bus.has_subscribers(LABEL_PICKED)
    bus.publish(LABEL_PICKED, "k1")
    off()
    off()  # a second call does nothing
    assert not bus.has_subscribers(LABEL_PICKED)
    assert bus.publish(LABEL_PICKED, "k2") == 0 and got == ["k1"]


def test_a_failing_handler_is_reported_and_the_others_still_run(caplog):
    errors: list[tuple[str, str]] = []
    bus = EventBus(on_error=lambda ev, e: errors.append((ev.name, str(e))))
    got: list[str] = []

    def bad(_key: str) -> None:
        raise RuntimeError("boom")

    bus.subscribe(LABEL_PICKED, got.append)
    bus.subscribe(LABEL_PICKED, bad)
    bus.subscribe(LABEL_PICKED, lambda key: got.append(key + "!"))
    assert bus.publish(LABEL_PICKED, "k") == 2  # the publisher does not see the exception
    assert got == ["k", "k!"]
    assert errors == [("label_picked", "boom")]
    assert "handler of label_picked failed" in caplog.text


def test_a_failing_error_reporter_does_not_reach_the_publisher():
    def report(_ev, _e):
        raise ValueError("the reporter fails too")

    bus = EventBus(on_error=report)
    bus.subscribe(LABEL_PICKED, lambda _k: 1 / 0)
    assert bus.publish(LABEL_PICKED, "k") == 0


def test_subscriptions_changed_during_a_delivery_apply_from_the_next_publish():
    bus = EventBus()
    got: list[str] = []
    offs: list = []

    def first(key: str) -> None:
        got.append("first " + key)
        bus.subscribe(LABEL_PICKED, lambda k: got.append("late " + k))
        offs[0]()  # unsubscribes `second` while this delivery runs

    bus.subscribe(LABEL_PICKED, first)
    offs.append(bus.subscribe(LABEL_PICKED, lambda k: got.append("second " + k)))
    bus.publish(LABEL_PICKED, "1")
    assert got == ["first 1", "second 1"]  # the delivery under way still had `second`, not `late`
    got.clear()
    offs[0] = lambda: None
    bus.publish(LABEL_PICKED, "2")
    assert got == ["first 2", "late 2"]  # `late` from the first delivery; the one added now runs next time


def test_events_are_compared_by_name():
    bus = EventBus()
    got: list[int] = []
    bus.subscribe(Event("x"), got.append)
    assert bus.publish(Event("x"), 1) == 1 and got == [1]
