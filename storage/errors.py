"""The storage layer's bad-input errors (one-line messages: what was wrong, how to fix it)."""


class StoreError(Exception):
    """A request the store refuses: unknown id, undecodable image, invalid box, ..."""


class AlreadyExists(StoreError):
    """A name or key that must be unique is taken: an environment's or a user's name, the key of
    a job that is still queued or running."""


class StaleVersion(StoreError):
    """A save based on a version of a capture that someone else has replaced since."""
