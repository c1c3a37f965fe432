"""The storage layer's bad-input errors (one-line messages: what was wrong, how to fix it)."""


class StoreError(Exception):
    """A request the store refuses: unknown id, undecodable image, invalid box, ..."""


class StaleVersion(StoreError):
    """A save based on a version of a capture that someone else has replaced since."""
