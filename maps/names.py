"""The one rule for names that become file names: maps, and the nodes and edges of a map.

A name is 1-100 ASCII letters, digits, ``_``, ``-`` or ``.``, starts with a letter or a
digit (so it is never hidden, never ``..`` and never an option), and does not end with a
map file suffix (so ``NAME`` plus a suffix never reads as another map's file).
"""

from __future__ import annotations

import re

__all__ = ["MAP_SUFFIXES", "NAME_PATTERN", "check_name"]

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")
MAP_SUFFIXES = (".txt", ".lmap", ".hmap")


def check_name(name: object, what: str = "map name") -> str:
    """Return ``name`` if it follows the naming rule (module notes), else raise ValueError.

    Parameters
    ----------
    name : str
        The name to check.
    what : str
        What the name is, for the message (``"map name"``, ``"node name"``).

    Raises
    ------
    ValueError
        Naming ``what``, the value and the rule.
    """
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name) or name.endswith(MAP_SUFFIXES):
        raise ValueError(
            f"{what} {name!r} must be 1-100 letters, digits, '_', '-' or '.', start "
            "with a letter or digit, and carry no suffix (e.g. 'corridor')"
        )
    return name
