"""Exception types of vicdmp."""


class InputError(ValueError):
    """Bad input data or configuration; the message names file/row/key, expected and got."""
