"""The one timestamp format of the database: UTC, ISO 8601 with microseconds, so that text
order is time order in every table."""
from __future__ import annotations

import time
from datetime import datetime, timezone


def utc(offset_s: float = 0.0, *, at: float | None = None) -> str:
    """The UTC time `offset_s` seconds from `at` (seconds since the epoch; default now), as
    "2026-12-20T15:04:05.123456+00:00"."""
    moment = (time.time() if at is None else at) + offset_s
    return datetime.fromtimestamp(moment, tz=timezone.utc).isoformat(timespec="microseconds")
