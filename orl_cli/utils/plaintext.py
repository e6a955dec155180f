"""Text from files made safe to print: no control characters, no undecodable bytes.

Method names, paths and other strings read from a manifest, a task file or a CSV reach the
terminal; an ESC or OSC sequence in them would be run by the terminal (colours, titles,
hyperlinks, worse). ``printable`` removes every C0/C1 control character (tab and newline
included: every value printed is one line) and the bidirectional controls (U+202E...), and
turns the lone surrogates that stand for undecodable bytes in file names (``os.fsdecode``)
into ``\\xNN``; rich's markup is never applied to such text (the CLI's consoles print no
markup).
"""

from __future__ import annotations

import re

from .atomic import NAME_MAX

# C0 and C1 controls, and the bidirectional controls that reorder what a terminal shows
# (U+202E RIGHT-TO-LEFT OVERRIDE makes "txt.exe" look like "exe.txt"), and line separators
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u061c\u200e\u200f\u2028-\u202e\u2066-\u2069]")


def printable(text) -> str:
    """``str(text)`` without control characters, undecodable bytes as ``\\xNN``."""
    s = str(text)
    if not s.isprintable():
        try:  # bytes of a file name that did not decode: shown as they were
            raw = s.encode("utf-8", "surrogateescape")
        except UnicodeEncodeError:  # other lone surrogates (e.g. from JSON "\\ud800")
            raw = s.encode("utf-8", "surrogatepass")
        s = raw.decode("utf-8", "backslashreplace")
        s = _CONTROL.sub("", s)
    return s


def printable_lines(text) -> str:
    """``printable`` line by line: the newlines of a multi-line message kept, nothing else."""
    return "\n".join(printable(line) for line in str(text).split("\n"))


def printable_char(ch: str) -> str:
    """One character of a map as printed: itself if printable, else U+FFFD (one cell)."""
    return ch if len(ch) == 1 and printable(ch) == ch else "\ufffd"


def is_utf8(text: str) -> bool:
    """Whether a path string is valid UTF-8 (pyarrow and rich need it)."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def is_valid_name(name) -> bool:
    """An experiment name: a letter or digit, then letters, digits, '-', '_' or '.' (it names
    a directory of the store)."""
    if not isinstance(name, str) or not name or not name[0].isalnum():
        return False
    return name.replace("-", "").replace("_", "").replace(".", "").isalnum()


def check_name_bytes(name: str, what: str) -> None:
    """A name that becomes a directory of the store fits in one file name (NAME_MAX bytes),
    refused before the store is touched (not once the manifest names it)."""
    size = len(name.encode("utf-8", "surrogateescape"))
    if size > NAME_MAX:
        from orl_cli.errors import OrlError

        raise OrlError(
            f"{what} has {size} bytes: it names a directory of the store, at most {NAME_MAX} "
            "bytes; give a shorter one"
        )
