"""Offending text quoted in one-line error messages, cut to a bounded length.

Every refusal quotes what it refuses so the reader can find it, but never more than about
:data:`QUOTED` characters of it (a 100,000-digit number is not repeated whole).
"""

from __future__ import annotations

#: The longest quotation of offending text in an error message (characters, quotes included).
QUOTED = 80


def quoted(text: str, limit: int = QUOTED) -> str:
    """``repr(text)``, cut to at most ``limit`` characters (``...`` where cut).

    Examples
    --------
    >>> quoted('O.5')
    "'O.5'"
    >>> quoted('9' * 1000, 12)
    "'9999999...'"
    """
    shown = repr(text)
    if len(shown) <= limit:
        return shown
    return shown[: max(limit - 4, 1)] + "...'"
