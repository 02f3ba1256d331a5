"""The packages live under one namespace, ``exanav``, and are never loaded under two names.

``kernels/ pipeline/ robot/ maps/`` sit at the repository root and install as
``exanav.kernels`` and so on (pyproject's ``package-dir``). A module imported both as
``exanav.kernels.horizon`` and under its bare name (without ``exanav.``) would run twice:
two Warp modules, two copies of every module-level table and cache, and classes that fail
``isinstance`` across the two. These tests fail if any code path loads a module under its bare name.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("kernels", "pipeline", "robot", "maps")
DATA_SUFFIXES = {".json", ".png", ".jpg", ".md", ".txt"}

# Imports every module of the four packages (not the ``__main__`` ones, which run the CLI),
# then the console script's target with --help, and reports what got loaded, and from where.
_PROBE = r"""
import contextlib, importlib, io, json, pkgutil, sys
from pathlib import Path

root = Path(sys.argv[1])
import exanav
names = []
for pkg in ("kernels", "pipeline", "robot", "maps"):
    package = importlib.import_module("exanav." + pkg)
    names.append(package.__name__)
    for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
        if not info.name.endswith("__main__"):
            importlib.import_module(info.name)
            names.append(info.name)
from exanav.pipeline.cli import main
out = io.StringIO()
with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
    main(["--help"])
bare = sorted(n for n in sys.modules if n.split(".")[0] in ("kernels", "pipeline", "robot",
                                                            "maps"))
outside = sorted(
    n for n, m in list(sys.modules.items())
    if getattr(m, "__file__", None) and not n.startswith("exanav.") and n != "exanav"
    and Path(m.__file__).resolve().is_relative_to(root)
    and Path(m.__file__).resolve().relative_to(root).parts[0] in ("kernels", "pipeline",
                                                                   "robot", "maps")
)
print(json.dumps({"imported": names, "bare": bare, "outside": outside,
                  "help": out.getvalue()}))
"""


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(extra)
    return env


def test_every_module_and_the_cli_load_only_under_exanav(tmp_path):
    """Importing every module and running ``exanav --help`` loads no bare-named module."""
    done = subprocess.run([sys.executable, "-c", _PROBE, str(ROOT)], cwd=tmp_path,
                          env=_env(PYTHONPATH=str(ROOT)), capture_output=True, text=True,
                          timeout=600, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout.splitlines()[-1])
    assert report["bare"] == [], f"loaded under a bare name: {report['bare']}"
    assert report["outside"] == [], f"loaded outside the namespace: {report['outside']}"
    imported = set(report["imported"])
    # every source file of the four packages was reached by the walk
    files = {".".join(("exanav", *p.relative_to(ROOT).with_suffix("").parts))
             for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")
             if "__pycache__" not in p.parts and p.name != "__main__.py"}
    files = {f.removesuffix(".__init__") for f in files}
    assert files <= imported, sorted(files - imported)
    assert "usage: exanav" in report["help"]


def test_this_test_run_loaded_no_bare_named_module():
    """No test or fixture collected so far imported a module under its bare name."""
    bare = sorted(n for n in sys.modules if n.split(".")[0] in PACKAGES)
    assert bare == []
    import exanav.kernels

    assert Path(exanav.kernels.__file__).resolve() == ROOT / "kernels" / "__init__.py"


def test_kernels_compile_and_run_under_the_namespace():
    """Warp names each kernel's module after the Python module: ``exanav.kernels._x_kernels``."""
    import warp as wp

    from exanav.kernels import _horizon_kernels
    from exanav.kernels.horizon import detect_horizon, stripe_bounds
    from tests.horizon_scenes import scene

    img, line = scene(np.random.default_rng(3), 103)
    result = detect_horizon(img, device="cpu")
    start, stop = stripe_bounds(img.shape[0], 10, result.stripe)
    assert start <= line[img.shape[1] // 2] < stop, result
    kernels = [v for v in vars(_horizon_kernels).values() if isinstance(v, wp.Kernel)]
    assert kernels
    assert {k.module.name for k in kernels} == {"exanav.kernels._horizon_kernels"}


def _probe_clean(tmp_path: Path, names: list[str]) -> dict[str, bool]:
    code = ("import importlib.util, json, sys; "
            "print(json.dumps({n: importlib.util.find_spec(n) is not None "
            "for n in sys.argv[1:]}))")
    done = subprocess.run([sys.executable, "-c", code, *names], cwd=tmp_path, env=_env(),
                          capture_output=True, text=True, timeout=120, check=True)
    return json.loads(done.stdout)


def test_an_installed_exanav_adds_no_top_level_package(tmp_path):
    """Installed (wheel or ``pip install -e .``), only ``exanav`` is importable, not ``kernels``."""
    found = _probe_clean(tmp_path, ["exanav", *PACKAGES])
    if not found.pop("exanav"):
        pytest.skip("exanav is not installed in this interpreter (a source checkout on "
                    "PYTHONPATH): nothing to check")
    assert not any(found.values()), f"importable outside the namespace: {found}"


def _package_folders() -> set[str]:
    """Folders that must be packages of the wheel: any that holds code or data to ship."""
    found = set()
    for pkg in PACKAGES:
        for folder in [ROOT / pkg, *(p for p in (ROOT / pkg).rglob("*") if p.is_dir())]:
            rel = folder.relative_to(ROOT)
            if "__pycache__" in rel.parts or not all(part.isidentifier() for part in rel.parts):
                continue
            if any(f.is_file() and f.suffix in {".py", *DATA_SUFFIXES} for f in folder.iterdir()):
                found.add("exanav." + ".".join(rel.parts))
    return found


def test_pyproject_installs_the_tree_under_exanav():
    """pyproject lists every package folder of the tree, under exanav, and the console script."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    setuptools = config["tool"]["setuptools"]
    assert setuptools["package-dir"] == {"exanav": "exanav",
                                         **{f"exanav.{p}": p for p in PACKAGES}}
    listed = set(setuptools["packages"])
    assert all(p == "exanav" or p.startswith("exanav.") for p in listed), sorted(listed)
    assert listed == {"exanav"} | _package_folders(), (
        "pyproject's [tool.setuptools] packages must match the tree; missing: "
        f"{sorted(_package_folders() - listed)}, extra: {sorted(listed - _package_folders())}")
    assert config["project"]["scripts"] == {"exanav": "exanav.pipeline.cli:main"}
    # the data suffixes this test (and rewrite's package list) count are the ones shipped
    shipped = {pattern.removeprefix("*") for pattern in setuptools["package-data"]["*"]}
    assert shipped == DATA_SUFFIXES


def test_mutation_testing_names_files_of_the_installed_layout():
    """mutmut runs in a copy laid out as installed, so [tool.mutmut] paths start with exanav/."""
    mutmut = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mutmut"]
    assert mutmut["source_paths"] == ["exanav"]
    for path in mutmut["only_mutate"]:
        assert path.startswith("exanav/") and (ROOT / path.removeprefix("exanav/")).is_file(), path
