"""The worker's settings: plain data, kept in the data directory (`Store.setting`) so every
worker on the same data runs the same way.

    settings = WorkerSettings.load(store)
    WorkerSettings(qualified_recipe={"epochs": 2}).save(store)
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from app.errors import UsageError

KEY = "worker"
# Where a data directory's own general detector goes (it wins over the shipped one).
LOCAL_GENERAL = Path("models") / "general.pt"


@dataclass(frozen=True)
class WorkerSettings:
    general: str | None = None            # general detector checkpoint; None: LOCAL_GENERAL, else shipped
    qualified_recipe: dict[str, Any] = field(default_factory=dict)  # overrides of the config's QD recipe
    seed: int = 0                         # training seed (same labels + seed -> same model)
    debounce_s: float = 30.0              # wait this long after the last label edit before a (re-)run
    poll_s: float = 2.0                   # idle worker: how often to look for work
    heartbeat_s: float = 5.0              # running job: how often to beat and write progress
    stale_after_s: float = 60.0           # a running job silent this long is re-queued
    prelabel: bool = True                 # store the best model's detections on unlabelled captures
    prelabel_min_score: float = 0.05      # detections below this are not stored as suggestions
    deploy: bool = False                  # train QD100 on all four quarters once they are labelled
    # Assist models: a quick fine-tune on every capture labelled so far, whose detections are the
    # suggestions until a qualified model trained on more is there (never a row of the table).
    assist: bool = True
    assist_first: int = 8                 # the first once this many captures are labelled ...
    assist_growth: float = 1.5            # ... and again each time the labelled count grows this much
    assist_epochs: int = 10               # passes over the labelled captures

    @classmethod
    def load(cls, store) -> "WorkerSettings":
        """The data directory's settings (checked), or the defaults when none were saved."""
        data = store.setting(KEY)
        return cls() if data is None else cls.from_dict(data)

    def save(self, store) -> None:
        """Make these the data directory's settings, for every worker on it."""
        store.set_setting(KEY, self.to_dict())

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "WorkerSettings":
        """Checked: unknown names and values of the wrong type are refused with the reason."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise UsageError(f"unknown worker settings {unknown}; known: {sorted(known)}")
        for name, value in data.items():
            wanted = TYPES[name]
            if isinstance(value, bool) and bool not in wanted or not isinstance(value, wanted):
                names = " or ".join("null" if t is type(None) else t.__name__ for t in wanted)
                raise UsageError(f"worker setting {name} must be {names}, got {value!r}")
            if isinstance(value, (int, float)) and not isinstance(value, bool) and value < 0:
                raise UsageError(f"worker setting {name} must be 0 or more, got {value!r}")
            if name in POSITIVE and value <= 0:
                raise UsageError(f"worker setting {name} must be more than 0, got {value!r}")
            if name == "assist_growth" and value <= 1:
                raise UsageError(f"worker setting assist_growth must be more than 1 (1.5: again at half as many "
                                 f"labels more), got {value!r}")
        return cls(**data)

    def with_(self, **changes: Any) -> "WorkerSettings":
        return replace(self, **changes)


# What each setting may hold (JSON types; ints are fine where floats are asked for).
TYPES: dict[str, tuple[type, ...]] = {
    "general": (str, type(None)), "qualified_recipe": (dict,), "seed": (int,), "debounce_s": (int, float),
    "poll_s": (int, float), "heartbeat_s": (int, float), "stale_after_s": (int, float),
    "prelabel": (bool,), "prelabel_min_score": (int, float), "deploy": (bool,),
    "assist": (bool,), "assist_first": (int,), "assist_growth": (int, float), "assist_epochs": (int,),
}
POSITIVE = ("poll_s", "heartbeat_s", "stale_after_s", "assist_first", "assist_epochs")


def general_checkpoint(store, settings: WorkerSettings) -> Path:
    """The general detector the protocol starts from: `settings.general`, else the data
    directory's models/general.pt, else the shipped one. UsageError when there is none."""
    if settings.general:
        path = Path(settings.general)
        path = path if path.is_absolute() else store.data_dir / path
        if not path.is_file():
            raise UsageError(f"the configured general detector {path} does not exist; fix the "
                             "worker setting `general` or remove it to use the shipped detector")
        return path
    local = store.data_dir / LOCAL_GENERAL
    if local.is_file():
        return local
    from models.weights import shipped_general_path
    shipped = shipped_general_path(must_exist=False)
    if shipped.is_file():
        return shipped
    raise UsageError(f"no general detector is configured: copy a checkpoint to {local} (e.g. from "
                     "`doorqual train-general`) or set the worker setting `general` to one")
