"""The errors of configuration loading and validation."""

from distpatrol.errors import InputError


class ConfigError(InputError):
    """An invalid configuration value, naming its dotted key and where it came from."""

    def __init__(self, key: str, message: str, source: str = "") -> None:
        super().__init__(key, message, source)
        self.key = key
        self.message = message
        self.source = source

    def __str__(self) -> str:
        text = f"{self.key}: {self.message}" if self.key else self.message
        return f"{text} ({self.source})" if self.source else text


class Invalid(Exception):
    """A rule broken by the value of `key`, raised by a section's `check()`."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(key, message)
        self.key = key
        self.message = message

    def __str__(self) -> str:
        return f"{self.key}: {self.message}" if self.key else self.message
