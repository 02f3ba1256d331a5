"""Where the shared data sets are, and a loud skip when one is missing.

The photographs and seasonal images (``paths-dev``, ``stromovka-5x12``) are not part of
the repository: they live in ``../shared/data`` beside the checkout, or wherever
``$EXANAV_DATA`` points. A test that needs one calls :func:`require_data`, so that
without it the test is reported as skipped with the missing path, instead of running on
fewer images and passing as if nothing were missing.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

DATA_ENV = "EXANAV_DATA"


def data_root() -> Path:
    """``$EXANAV_DATA`` when set, else ``../shared/data`` beside the checkout."""
    env = os.environ.get(DATA_ENV)
    return Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "data"


def require_data(name: str, *, pattern: str = "*") -> Path:
    """Return the data set folder ``name``, or skip the test naming what is missing.

    ``pattern`` must match at least one file in it (an empty folder is missing too).
    """
    path = data_root() / name
    if not path.is_dir() or next(path.glob(pattern), None) is None:
        pytest.skip(
            f"data set {name!r} is missing: no {pattern} in {path} (put the shared data "
            f"there, or set {DATA_ENV} to the folder that holds {name.split('/')[0]}/)"
        )
    return path
