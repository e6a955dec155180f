"""TOML and JSON text read from a user's files, parsed one way everywhere (issue 22, class 8).

A byte-order mark (what some editors save first) is no reason to refuse a file; a value nested
deeper than any orl file needs is refused in one line, however deep (the parsers and the code
that walks their result recurse: 1 000 levels end in RecursionError).
"""

from __future__ import annotations

import json
import tomllib

from orl_cli.errors import OrlError

MAX_DEPTH = 32  # levels of tables/lists: orl's files use at most 4
BOM = "\ufeff"


def loads_toml(text: str, where) -> dict:
    """The TOML document ``text`` (of file ``where``), depth checked."""
    try:
        d = tomllib.loads(text.removeprefix(BOM))
    except tomllib.TOMLDecodeError as exc:
        raise OrlError(f"{where}: not valid TOML ({exc})") from None
    except RecursionError:
        raise too_deep(where, "TOML") from None
    check_depth(d, where, "TOML")
    return d


def loads_json(text: str, where):
    """The JSON document ``text`` (of file ``where``), depth checked."""
    try:
        d = json.loads(text.removeprefix(BOM))
    except json.JSONDecodeError as exc:
        raise OrlError(f"{where}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    except RecursionError:
        raise too_deep(where, "JSON") from None
    check_depth(d, where, "JSON")
    return d


def too_deep(where, kind: str, limit: int = MAX_DEPTH) -> OrlError:
    return OrlError(
        f"{where}: {kind} nested too deeply (more than {limit} levels; no orl file nests so)"
    )


def check_depth(obj, where, kind: str = "the file", limit: int = MAX_DEPTH) -> None:
    """Refuse ``obj`` if its dicts and lists nest more than ``limit`` levels (no recursion)."""
    stack = [(obj, 1)]
    while stack:
        x, depth = stack.pop()
        if isinstance(x, dict | list):
            if depth > limit:
                raise too_deep(where, kind, limit)
            stack.extend((v, depth + 1) for v in (x.values() if isinstance(x, dict) else x))
