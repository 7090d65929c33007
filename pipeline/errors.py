"""One exception type for bad input; the CLI prints its message as one line and exits non-zero."""


class LangvideoError(Exception):
    """Bad input or a broken artifact: the message says what, where and how to fix it."""


class ConfigError(LangvideoError):
    """A params file with an unknown key or a value of the wrong type."""


class ArtifactError(LangvideoError):
    """A missing, corrupt or wrongly shaped artifact file."""


def one_line(exc: BaseException) -> str:
    """The first line of an exception's message, or its type when it has none: for a one-line error."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
