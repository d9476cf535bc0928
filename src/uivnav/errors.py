"""The one exception type users see: the CLI prints its message on one line and exits non-zero."""


class UivnavError(Exception):
    """A user-facing error (bad input, missing file, unsupported option).

    Raise it with a message that names the offending value; ``uivnav`` prints
    ``error: <message>`` and exits with status 2, never a traceback.
    """
