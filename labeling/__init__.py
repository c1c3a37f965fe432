"""The labelling domain: boxes, door statuses, validation, edits, quarters, import/export."""
from storage.records import Box, DoorStatus

from labeling.errors import LabelError

__all__ = ["Box", "DoorStatus", "LabelError"]
