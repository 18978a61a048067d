"""Rows for printing a bag's topics (``radarviz inspect-bag``)."""

from __future__ import annotations

from typing import Any


def topic_rows(topics: list[Any]) -> list[dict[str, Any]]:
    """TopicInfo list -> table rows: topic, short type, message count, rate (Hz), points, frame id, fields."""
    rows = []
    for t in topics:
        fields = " ".join(t.fields)
        rows.append({"topic": t.topic, "type": t.msgtype.replace("/msg/", "/"), "messages": t.count,
                     "rate_hz": round(t.rate_hz, 2), "points": t.points or "", "frame_id": t.frame_id,
                     "fields": fields if len(fields) <= 60 else fields[:57] + "..."})
    return rows
