"""The tie rule's options of the commands that plan (``orl eval``, ``orl plan``, ``orl compare``,
``orl run``): near-ties of Q go to the lowest action index (``first``, the default) or to one of
the tied actions uniformly at random, seeded (``random``; ``orl_cli.planning.solve.tie_priority``).
"""

from __future__ import annotations

import typer

from orl_cli.errors import OrlError
from orl_cli.planning.solve import check_ties
from orl_cli.utils.limits import check_seed

TIES_HELP = (
    "How near-ties of Q are broken: first (the lowest action index, 'up') or random "
    "(uniform among the tied actions, seeded by --tie-seed)."
)


def ties_option():
    return typer.Option("first", "--ties", metavar="first|random", help=TIES_HELP)


def tie_seed_option():
    return typer.Option(
        None, "--tie-seed", metavar="SEED", help="Seed of --ties random (default 0)."
    )


def tie_rule(ties: str, tie_seed: int | None) -> tuple[str, int | None]:
    """(tie rule, its seed) of the options, checked: a seed for ``random`` only (0 unless
    given), so that a seed given with ``first`` is not silently ignored."""
    try:
        check_ties(ties)
    except OrlError as exc:
        raise OrlError(f"--ties: {exc}") from None
    if ties == "first":
        if tie_seed is not None:
            raise OrlError("--tie-seed seeds --ties random: add --ties random or drop it")
        return ties, None
    return ties, check_seed(0 if tie_seed is None else tie_seed, "--tie-seed")


def rule_info(ties: str, tie_seed: int | None) -> dict:
    """The tie rule as the commands' JSON reports it (as a policy file's metadata)."""
    return {"ties": ties} if tie_seed is None else {"ties": ties, "tie_seed": tie_seed}


def rule_suffix(ties: str, tie_seed: int | None) -> str:
    """What the commands' text lines add for a random tie-break (nothing for the default)."""
    return "" if ties == "first" else f", ties: {ties} (seed {tie_seed})"
