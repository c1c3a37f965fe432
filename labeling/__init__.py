"""The labelling domain: boxes, door statuses, validation, edits, quarters, import/export."""
from storage.records import Box, DoorStatus

__all__ = ["Box", "DoorStatus"]
