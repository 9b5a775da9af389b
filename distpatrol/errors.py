"""The errors a user's input causes: the CLI prints their one-line message and exits with code 2."""


class InputError(ValueError):
    """A file, key or value given by the user that cannot be used; the message names it."""


class MissingFileError(InputError, FileNotFoundError):
    """A file or folder the user named is not there (still a FileNotFoundError for callers that expect one)."""
