"""Wording shared by the messages of every command: a count and the noun that agrees with it.

Example:
    >>> plural(1, "frame"), plural(3, "frame"), inflect(2, "is", "are")
    ('1 frame', '3 frames', 'are')
"""

from __future__ import annotations

__all__ = ["inflect", "plural"]


def inflect(count: int, one: str, many: str | None = None) -> str:
    """The form of a word that agrees with ``count``: ``one`` for 1, else ``many`` (default ``one``
    + ``s``); e.g. ``inflect(n, "is", "are")``. The one rule of plurals in the project's messages."""
    return one if count == 1 else (one + "s" if many is None else many)


def plural(count: int, one: str, many: str | None = None) -> str:
    """``count`` and the noun that agrees with it (:func:`inflect`): ``"1 frame"``, ``"3 frames"``."""
    return f"{count} {inflect(count, one, many)}"
