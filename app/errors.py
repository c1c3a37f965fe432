"""The user-mistake convention of the command line.

Each package raises its own error type for bad input (`storage.StoreError`,
`labeling.LabelError`, `models.ModelError`, `sim.SimError`, `app.errors.UsageError`); the
command line turns any of them into one line on stderr and exit status 2. Anything else is a bug
and keeps its traceback.
"""


class UsageError(Exception):
    """Bad input to a command: the message says what was wrong and how to fix it."""


def user_error_types() -> tuple[type[BaseException], ...]:
    """Every package's bad-input error, imported only when an error is being reported, so that
    `doorqual --help` does not load torch and MuJoCo."""
    from labeling import LabelError
    from models import ModelError
    from sim import SimError
    from storage import StoreError

    return (UsageError, StoreError, LabelError, ModelError, SimError)
