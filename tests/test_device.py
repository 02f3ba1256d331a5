import numpy as np
import pytest

from exanav.kernels import device as kdev


def test_explicit_cpu_wins_over_environment(monkeypatch):
    monkeypatch.setenv("EXANAV_DEVICE", "cuda:7")
    assert kdev.resolve_device("cpu") == "cpu"


def test_environment_used_when_no_argument(monkeypatch):
    monkeypatch.setenv("EXANAV_DEVICE", "cpu")
    assert kdev.resolve_device(None) == "cpu"


def test_auto_picks_cuda_only_when_present(monkeypatch):
    monkeypatch.delenv("EXANAV_DEVICE", raising=False)
    expected = "cuda:0" if kdev.cuda_available() else "cpu"
    assert kdev.resolve_device(None) == expected
    assert kdev.resolve_device("auto") == expected


@pytest.mark.parametrize("bad", ["gpu", "cuda:x", "tpu:0"])
def test_unknown_device_names_the_value_and_the_fix(bad):
    with pytest.raises(ValueError, match=rf"device='{bad}'.*use 'cpu'"):
        kdev.resolve_device(bad)


def test_missing_cuda_index_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("EXANAV_DEVICE", raising=False)
    with pytest.raises(ValueError, match="CUDA device"):
        kdev.resolve_device("cuda:99")


def test_bad_environment_value_names_the_variable(monkeypatch):
    monkeypatch.setenv("EXANAV_DEVICE", "banana")
    with pytest.raises(ValueError, match="EXANAV_DEVICE='banana'"):
        kdev.resolve_device(None)


def test_cache_dir_follows_warp_cache_path(monkeypatch, tmp_path):
    monkeypatch.setenv("WARP_CACHE_PATH", str(tmp_path / "wc"))
    assert kdev.cache_dir() == tmp_path / "wc"


def test_cache_dir_is_inside_the_virtualenv(monkeypatch):
    import sys

    monkeypatch.delenv("WARP_CACHE_PATH", raising=False)
    if sys.prefix == sys.base_prefix:
        pytest.skip("not running inside a virtual environment")
    assert str(kdev.cache_dir()).startswith(sys.prefix)


def test_package_level_kernels_are_the_callables(rng):
    """``exanav.kernels.quickshift(img)`` works whichever submodules were imported first."""
    import importlib

    from exanav import kernels

    for name in kernels.__all__:
        importlib.import_module(kernels._LAZY.get(name, "exanav.kernels.device"))
    img = rng.integers(0, 256, (24, 32, 3), dtype=np.uint8)
    labels = kernels.quickshift(img, device="cpu")
    assert labels.shape == (24, 32) and labels.min() == 0
    for name in ("quickshift", "median_blur", "rgb_to_hsv", "segment_stats", "detect_horizon"):
        value = getattr(kernels, name)
        assert callable(value) and not isinstance(value, type(kernels)), name
