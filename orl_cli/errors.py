"""Library exceptions; the CLI turns them into one-line user errors (exit 2)."""


class OrlError(ValueError):
    """Bad input or an impossible request: the message names the problem and the fix."""
