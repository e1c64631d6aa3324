"""The number-and-finite check that calibrate's command-line values share.

``--columns NAME@OFFSET`` (:class:`~.logs.Column`) and ``--reference NAME=VALUE``
(:mod:`~.references`) each read a number from text and refuse one that is not finite; each
raises its own error type with its own advice, around :func:`finite_number`'s reason.
"""

from __future__ import annotations

import math

__all__ = ["finite_number"]


def finite_number(text: str) -> float:
    """``float(text)`` where that is a finite number.

    Raises
    ------
    ValueError
        Whose message is the reason, to follow the quoted text in the caller's own error:
        ``"is not a number"`` or ``"is not finite"`` (inf, nan).
    """
    try:
        value = float(text)
    except ValueError:
        raise ValueError("is not a number") from None
    if not math.isfinite(value):
        raise ValueError("is not finite")
    return value
