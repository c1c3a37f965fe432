"""Storage: the SQLite schema and migrations, the content-addressed images, typed records."""
from storage.errors import AlreadyExists, StaleVersion, StoreError
from storage.records import (
    Box,
    Capture,
    CaptureCount,
    DoorStatus,
    Environment,
    HistoryEntry,
    NewCapture,
    QuarterCount,
    Suggestion,
)
from storage.store import Store

__all__ = [
    "AlreadyExists", "Box", "Capture", "CaptureCount", "DoorStatus", "Environment", "HistoryEntry",
    "NewCapture", "QuarterCount", "StaleVersion", "Store", "StoreError", "Suggestion",
]
