"""Per-frame perception and navigation around the kernels, and the command line."""

from __future__ import annotations

import importlib
from typing import Any

# public name -> module that defines it (imported lazily: no Warp work at import time)
_LAZY = {
    "PathFollower": "exanav.pipeline.path_following",
    "PathFollowerConfig": "exanav.pipeline.path_following",
    "PathResult": "exanav.pipeline.path_following",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'exanav.pipeline' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
