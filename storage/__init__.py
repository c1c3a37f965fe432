"""Storage: the SQLite schema and migrations, the content-addressed images, typed records."""
from storage.errors import StaleVersion, StoreError
from storage.records import (
    Box,
    Capture,
    DoorStatus,
    Environment,
    HistoryEntry,
    NewCapture,
    QuarterCount,
    Suggestion,
)
from storage.store import Store

__all__ = [
    "Box", "Capture", "DoorStatus", "Environment", "HistoryEntry", "NewCapture", "QuarterCount",
    "StaleVersion", "Store", "StoreError", "Suggestion",
]
