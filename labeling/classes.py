"""Mapping a dataset's class names to door statuses (`--classes "closed=closed,semi=closed"`)."""
from __future__ import annotations

from collections import Counter

from storage.records import DoorStatus

from labeling.errors import LabelError

DEFAULT_CLASSES: dict[str, DoorStatus | None] = {"closed": DoorStatus.CLOSED, "open": DoorStatus.OPEN}
TARGETS: dict[str, DoorStatus | None] = {"closed": DoorStatus.CLOSED, "open": DoorStatus.OPEN,
                                         "ignore": None}


def parse_classes(text: str | dict | None) -> dict[str, DoorStatus | None]:
    """The class mapping: the defaults (closed, open) plus `NAME=closed|open|ignore` pairs.
    Names compare case-insensitively; `ignore` drops that class's boxes."""
    mapping = dict(DEFAULT_CLASSES)
    if not text:
        return mapping
    pairs = text.items() if isinstance(text, dict) else (
        item.split("=", 1) if "=" in item else (item, None) for item in text.split(",") if item.strip())
    for name, target in pairs:
        name = str(name).strip().lower()
        target_name = str(target).strip().lower() if target is not None else ""
        if not name or target_name not in TARGETS:
            raise LabelError(
                f"--classes: {name or '?'}={target_name or '?'} is not NAME=closed, NAME=open or "
                'NAME=ignore; write e.g. --classes "closed=closed,open=open,semi=closed"'
            )
        mapping[name] = TARGETS[target_name]
    return mapping


def check_mapped(labels: Counter, mapping: dict[str, DoorStatus | None]) -> None:
    """Raise LabelError listing every class name (with its box count) the mapping lacks."""
    missing = {name: n for name, n in labels.items() if name.strip().lower() not in mapping}
    if missing:
        listed = ", ".join(f"{name!r} ({n} box{'es' if n != 1 else ''})" for name, n in sorted(missing.items()))
        example = ",".join(f"{name}=closed" for name in sorted(missing))
        raise LabelError(
            f"classes not mapped to closed/open: {listed}; map them with "
            f'--classes "{example}" (targets: closed, open, ignore)'
        )


def status_of(label: str, mapping: dict[str, DoorStatus | None]) -> DoorStatus | None:
    return mapping[label.strip().lower()]
