"""exanav: vision-based navigation for a small robot with one camera and wheel odometry.

The code lives in four packages, imported under this namespace: :mod:`exanav.kernels`
(Warp kernels), :mod:`exanav.pipeline` (per-frame perception, navigation and the command
line), :mod:`exanav.robot` (the robot, its link and the simulator) and :mod:`exanav.maps`
(map types and formats).

An installed wheel holds them in ``exanav/kernels`` and so on, beside this file. A source
checkout keeps the folders ``kernels/``, ``pipeline/``, ``robot/`` and ``maps/`` at the
repository root, beside this package's folder, and pyproject's ``package-dir`` maps them
under ``exanav`` when it builds. So that a checkout also runs without being installed
(``PYTHONPATH=$PWD``: the GPU machine, the bench scripts), the repository root is appended
to this package's search path there; ``exanav.kernels`` then resolves to ``./kernels``.
Only a package folder that does not hold the packages itself does this, so an installed
copy never searches its parent (site-packages) for them.
"""

from __future__ import annotations

from pathlib import Path

_HERE = Path(__file__).resolve().parent
_ROOT = _HERE.parent
if not (_HERE / "kernels").is_dir() and (_ROOT / "kernels" / "__init__.py").is_file():
    __path__.append(str(_ROOT))
