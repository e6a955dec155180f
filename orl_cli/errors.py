"""Library exceptions; the CLI turns them into one-line user errors (exit 2)."""


class OrlError(ValueError):
    """Bad input or an impossible request: the message names the problem and the fix."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would raise KeyboardInterrupt (so that every ``finally``
    that removes a temporary file runs, as it does on Ctrl-C)."""
