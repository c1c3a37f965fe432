"""The labelling layer's bad-input error."""


class LabelError(ValueError):
    """Bad labelling input (a label file, a class mapping, a box): the one-line message names
    the file and the box and says how to fix it."""
