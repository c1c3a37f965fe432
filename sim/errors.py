"""The simulator's bad-input error (the command line turns it into one line and exit status 2)."""


class SimError(Exception):
    """Bad input to the simulator: the message says what was wrong and how to fix it."""
