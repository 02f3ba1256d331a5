"""Shared pytest fixtures: the ``--device`` option and seeded data.

``--device cpu`` (default) runs kernel tests on the CPU; ``--device all`` adds ``cuda:0``
when Warp sees a GPU; ``--device cuda`` runs on the GPU only.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.data_sets import require_data


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--device",
        action="store",
        default="cpu",
        help="devices for kernel tests: cpu (default), cuda, or all (cpu + cuda:0 if present)",
    )


def _devices(config: pytest.Config) -> list[str]:
    from exanav.kernels.device import cuda_available

    choice = config.getoption("--device")
    if choice == "cpu":
        return ["cpu"]
    if choice in ("cuda", "cuda:0"):
        return ["cuda:0"] if cuda_available() else []
    if choice == "all":
        return ["cpu", "cuda:0"] if cuda_available() else ["cpu"]
    raise pytest.UsageError(f"--device={choice!r}: use cpu, cuda or all")


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "device" in metafunc.fixturenames:
        devices = _devices(metafunc.config)
        if not devices:
            devices = [pytest.param("cuda:0", marks=pytest.mark.skip(reason="no CUDA device"))]
        metafunc.parametrize("device", devices)


@pytest.fixture
def cuda_device() -> str:
    """``cuda:0`` when present; the test is skipped otherwise."""
    from exanav.kernels.device import cuda_available

    if not cuda_available():
        pytest.skip("no CUDA device")
    return "cuda:0"


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator, fresh for each test."""
    return np.random.default_rng(12345)


@pytest.fixture(params=["natural", "paths-dev"])
def photos(request: pytest.FixtureRequest) -> dict[str, np.ndarray]:
    """Test photographs by name: scikit-image's, then the shared ``paths-dev`` set.

    The ``paths-dev`` case is skipped, naming the missing folder, when the shared data is
    not there (see :mod:`tests.data_sets`).
    """
    from tests import kernel_refs

    if request.param == "natural":
        return kernel_refs.natural_images()
    require_data("paths-dev/images", pattern="*.png")
    photos = kernel_refs.path_photos()
    assert photos, f"no readable photograph in {kernel_refs.photo_dir()}"
    return photos
