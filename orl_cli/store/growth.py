"""How a store grows with its spec: the rules of ``ResultStore`` for rows per (task, method).

An offline spec (``Spec.grows``) keys its rows by its setting fingerprint and each row's
method label (``experiments/fingerprints.py``). A manifest entry of schema 2 holds the setting
fingerprint and ``methods``, every method whose rows the entry may hold; one of schema 1 holds
the legacy fingerprint of its spec's methods. A spec of the same setting may add methods,
N values and runs, or leave some out; a spec that both leaves out stored methods and adds new
ones is refused, since that is how a changed method (another grid, other parameters) looks.

Specs that do not grow (online specs: their task files are named by method index) keep one
fingerprint for the whole spec, compared as it is.
"""

from __future__ import annotations

from orl_cli.errors import OrlError


def grows(spec) -> bool:
    return getattr(spec, "grows", False)


def entry_methods(entry: dict | None) -> list[str]:
    """The methods a manifest entry may hold rows of (schema 1: its spec's)."""
    if not entry:
        return []
    return list(entry.get("methods", entry["spec"]["methods"]))


def entry_matches(entry: dict, spec) -> bool:
    """Whether a manifest entry holds results of ``spec``'s setting (or, for a spec that
    does not grow, of the spec itself)."""
    if not grows(spec):
        return entry["fingerprint"] == spec.fingerprint
    if "methods" in entry:  # schema 2: the setting fingerprint
        return entry["fingerprint"] == spec.fingerprint
    return entry["fingerprint"] == spec.legacy_fingerprint(entry["spec"]["methods"])


def foreign_prints(prints: list[str], methods: list[str], spec, legacy: dict) -> list[str]:
    """The fingerprints of a task file's rows (``prints``, one per row, with the rows'
    ``methods``) that are not ``spec``'s: neither its setting fingerprint nor, for the rows
    of a store of schema 1, the legacy fingerprint of the methods they were computed with.
    ``legacy`` caches legacy fingerprints by methods across the files of one check."""
    by_print: dict[str, list[str]] = {}
    for p, m in zip(prints, methods, strict=True):
        by_print.setdefault(p, []).append(m)
    bad = []
    for p, ms in by_print.items():
        if p == spec.fingerprint:
            continue
        if grows(spec):
            key = tuple(ms)  # rows in the order of the spec that wrote them
            if key not in legacy:
                legacy[key] = spec.legacy_fingerprint(key)
            if p == legacy[key]:
                continue
        bad.append(str(p))
    return sorted(bad)


def check_methods(where: str, spec, known: list[str]) -> None:
    """Refuse a spec that leaves out some of the ``known`` methods of ``where`` (the entry's
    and its files') and adds others: it is a changed method, not a grown spec."""
    if not grows(spec) or not known:
        return
    added = [m for m in spec.methods if m not in known]
    dropped = [m for m in known if m not in spec.methods]
    _check_label_change(where, added, dropped)
    if added and dropped:
        raise OrlError(
            f"{where} holds results of {_names(dropped)}, which this spec leaves out, and this "
            f"spec adds {_names(added)}: a spec may add methods or leave some out, not both "
            "(a changed grid or parameter is another method); list both to keep the stored "
            "rows beside the new ones, or use --run-id NEW to keep both apart"
        )


def _check_label_change(where: str, added: list[str], dropped: list[str]) -> None:
    """Name the cause when a stored label is how older orl wrote an added one (numbers as
    %g): the same spec, refused only because labels now write numbers exactly."""
    from orl_cli.estimators.methods import label_before_exact_numbers

    for new in added:
        old = label_before_exact_numbers(new)
        if old != new and old in dropped:
            raise OrlError(
                f"{where} holds results of {old}, the label orl wrote before it wrote label "
                f"numbers exactly; this spec's {new} may be that method or another one of the "
                f"same six digits: use --run-id NEW (or another --results) to compute {new} "
                "under its exact label"
            )


def _names(methods: list[str]) -> str:
    return ", ".join(methods)


def known_methods(entry: dict | None, stored: dict, spec) -> list[str]:
    """The methods with rows in the entry's task files (``stored``: key -> methods in the
    file, every file of the run id), in the entry's order, then the spec's, then sorted. A
    method the entry names but no file holds (a growth interrupted before its first task was
    stored) is not known: it holds no result a spec could leave out."""
    in_files = set().union(*stored.values()) if stored else set()
    known = [m for m in entry_methods(entry) if m in in_files]
    order = {m: i for i, m in enumerate(spec.methods)}
    for m in sorted(in_files - set(known), key=lambda m: (order.get(m, len(order)), m)):
        known.append(m)
    return known


def needed(spec, in_file: frozenset | None) -> tuple[str, ...] | None:
    """The methods a task still needs: None if it has no file (the whole task), else those of
    ``spec`` its file lacks (always none for a spec that does not grow)."""
    if in_file is None:
        return None
    if not grows(spec):
        return ()
    return tuple(m for m in spec.methods if m not in in_file)


def grown_entry(spec, have: dict | None, known: list[str]) -> dict:
    """The manifest entry of ``spec`` after a run: schema 2 for a growing spec, its methods
    the known ones and the spec's; the largest run count asked for, so summaries show it."""
    entry = {"fingerprint": spec.fingerprint, "spec": spec.to_dict()}
    if grows(spec):
        entry["methods"] = known + [m for m in spec.methods if m not in known]
    if have:
        entry["spec"]["runs"] = max(have["spec"]["runs"], spec.runs)
    return entry
