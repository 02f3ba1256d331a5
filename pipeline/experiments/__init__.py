"""Seeded experiments run by ``exanav experiment NAME``.

Each module in this package exposes ``EXPERIMENTS``: a dict mapping an experiment name
to an :class:`Experiment`. The CLI discovers them, so adding an experiment means adding
a module.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from exanav.pipeline.experiments.params import Parameter

__all__ = ["Experiment", "registry"]


@dataclass(frozen=True)
class Experiment:
    """A named experiment.

    Attributes
    ----------
    name : str
        The name users type after ``exanav experiment``.
    summary : str
        One line for ``--help``.
    run : callable
        ``run(seed=int, device=str | None, **options) -> dict``; the dict is the JSON
        object printed by ``--json`` and must contain ``"experiment": name``.
    format_table : callable or None
        Turns that dict into human-readable text; None prints indented JSON.
    parameters : tuple of Parameter
        The options ``run`` takes from ``--set KEY=VALUE``, with their types
        (:mod:`exanav.pipeline.experiments.params`); the CLI refuses any other key and any value
        of the wrong type before the experiment starts.
    """

    name: str
    summary: str
    run: Callable[..., dict[str, Any]]
    format_table: Callable[[dict[str, Any]], str] | None = None
    parameters: tuple[Parameter, ...] = ()


def registry() -> dict[str, Experiment]:
    """Return every experiment defined by the modules of this package, by name."""
    found: dict[str, Experiment] = {}
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        for name, exp in getattr(module, "EXPERIMENTS", {}).items():
            if name in found:
                raise RuntimeError(f"experiment {name!r} defined twice ({info.name})")
            found[name] = exp
    return found
