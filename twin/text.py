"""Counts in words for what the commands print: ``1 step``, ``2 steps``.

Standard library only, and outside the layers: any module may use it.
"""

from __future__ import annotations

__all__ = ["counted"]


def counted(n: int | float, noun: str, plural: str | None = None, *, fmt: str = "{}") -> str:
    """``n`` and ``noun`` agreeing in number: ``counted(1, "step")`` is ``"1 step"``,
    ``counted(4096, "step", fmt="{:,}")`` is ``"4,096 steps"``.

    Parameters
    ----------
    n
        The count (``1`` takes the singular, every other value the plural).
    noun
        The singular (``"step"``, ``"physics step"``).
    plural
        The plural where it is not ``noun + "s"`` (``"breaches"``); default ``noun + "s"``.
    fmt
        How the number is written (``"{:,}"`` for thousands separators).
    """
    word = noun if n == 1 else (plural if plural is not None else noun + "s")
    return f"{fmt.format(n)} {word}"
