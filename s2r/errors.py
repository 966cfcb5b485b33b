"""One error type for bad user input: the CLI prints its message as one paragraph and exits 2."""
from __future__ import annotations

from typing import Iterable


class S2RError(Exception):
    """A user-facing error: what was wrong and what is accepted."""

    exit_code = 2


def unknown_name(kind: str, name: str, accepted: Iterable[str]) -> S2RError:
    """The standard 'not one of the accepted values' error, with a did-you-mean hint."""
    import difflib

    accepted = sorted(accepted)
    hint = difflib.get_close_matches(name, accepted, n=1)
    msg = f"Unknown {kind} {name!r}. Accepted values: {', '.join(accepted)}."
    if hint:
        msg += f" Did you mean {hint[0]!r}?"
    return S2RError(msg)
