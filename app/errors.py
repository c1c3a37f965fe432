"""The user-mistake convention of the command line.

Each package raises its own error type for bad input (`storage.StoreError`,
`labeling.LabelError`, `models.ModelError`, `sim.SimError`, `app.errors.UsageError`); the
command line turns any of them into one line on stderr and exit status 2. Anything else is a bug
and keeps its traceback.
"""


class UsageError(Exception):
    """Bad input to a command: the message says what was wrong and how to fix it."""


def user_error_types() -> tuple[type[BaseException], ...]:
    """Every package's bad-input error, collected lazily so `doorqual --help` stays fast."""
    types: list[type[BaseException]] = [UsageError]
    for module, name in (
        ("storage", "StoreError"),
        ("labeling", "LabelError"),
        ("models", "ModelError"),
        ("sim", "SimError"),
    ):
        try:
            types.append(getattr(__import__(module), name))
        except (ImportError, AttributeError):
            pass
    return tuple(types)
