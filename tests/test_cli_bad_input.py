"""Bad input of every class ends ``exanav`` with one line on stderr and exit status 2.

Each row is one class of bad input (a number out of range, not finite, not a number, a
missing or wrong-kind path, an unknown or mistyped experiment option, an image too small
or too large, a robot that does not answer); the command is refused before it opens a
device, decodes an image or moves a robot, and never with a traceback.
"""

from __future__ import annotations

import re
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from exanav.pipeline.cli import build_parser, main
from exanav.pipeline.experiments import registry
from exanav.pipeline.experiments.params import (
    ConfigError,
    Parameter,
    parameters_of,
    parse_options,
    settings_of,
)


def _png_header(path: Path, width: int, height: int) -> None:
    """Write a PNG whose header says ``width`` x ``height`` (no pixels: never decoded)."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + chunk
                     + struct.pack(">I", zlib.crc32(chunk)))


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, str]:
    import cv2

    root = tmp_path_factory.mktemp("bad-input")
    (root / "file.txt").write_text("not a folder, not an image")
    (root / "folder").mkdir()
    for name, (w, h) in {"huge": (8000, 6000), "tiny": (1, 1)}.items():
        ds = root / f"ds-{name}"
        (ds / "images").mkdir(parents=True)
        (ds / "ground_truth").mkdir()
        (ds / "ground_truth" / "angles.txt").write_text("0 5\n")
        for s in (1, 2):
            _png_header(ds / "images" / f"{s:02d}01.png", w, h)
    _png_header(root / "huge.png", 8000, 6000)
    cv2.imwrite(str(root / "one.png"), np.zeros((1, 1, 3), np.uint8))
    maps = root / "maps"
    return {"root": str(root), "file": str(root / "file.txt"), "folder": str(root / "folder"),
            "missing": str(root / "missing"), "maps": str(maps),
            "huge_ds": str(root / "ds-huge"), "tiny_ds": str(root / "ds-tiny"),
            "huge_png": str(root / "huge.png"), "one_png": str(root / "one.png")}


SIM = ["--sim", "square", "--auto", "--device", "cpu"]

#: (id, command line with {placeholders} from ``files``, text the one error line names)
BAD = [
    # numbers: zero, negative, not finite, not a number, too large
    ("teach-period-0", ["teach", "--map", "m", *SIM, "--period", "0"], "--period: 0 must be in"),
    ("teach-period-nan", ["teach", "--map", "m", *SIM, "--period", "nan"], "finite"),
    ("teach-period-text", ["teach", "--map", "m", *SIM, "--period", "abc"], "not a number"),
    ("teach-features-0", ["teach", "--map", "m", *SIM, "--features", "0"], "--features"),
    ("teach-upsample-huge", ["teach", "--map", "m", *SIM, "--upsample", "99999999999999999999"],
     "too large"),
    ("replay-loops-0", ["replay", "--map", "m", "--sim", "square", "--loops", "0"], "--loops"),
    ("replay-speed-inf", ["replay", "--map", "m", "--sim", "square", "--speed", "inf"], "finite"),
    ("replay-start-right-nan", ["replay", "--map", "m", "--sim", "square", "--start-right",
                                "nan"], "finite"),
    ("replay-max-steps-neg", ["replay", "--map", "m", "--sim", "square", "--max-steps", "-5"],
     ">= 1"),
    ("follow-rate-0", ["follow", "--sim", "square", "--rate", "0"], "--rate: 0"),
    ("follow-camera-neg", ["follow", "--camera", "-1"], "--camera: -1"),
    ("follow-temporal-2", ["follow", "--images", "{folder}", "--temporal", "2"], "--temporal"),
    ("follow-max-time-neg", ["follow", "--sim", "square", "--max-time", "-1"], "> 0"),
    ("explore-max-time-0", ["explore", "--map", "e", "--sim", "square", "--max-time", "0"], "> 0"),
    ("explore-pose-inf", ["explore", "--map", "e", "--sim", "square", "--pose", "0", "inf", "0"],
     "finite"),
    ("firmware-socket-neg", ["firmware-sim", "--socket", "-1"], "port in 0..65535"),
    ("firmware-socket-huge", ["firmware-sim", "--socket", "70000"], "port in 0..65535"),
    ("firmware-duration-0", ["firmware-sim", "--duration", "0"], "> 0"),
    ("firmware-sonar-neg", ["firmware-sim", "--sonar-mm", "-3"], "0..65535"),
    ("firmware-battery-nan", ["firmware-sim", "--battery-v", "nan"], "finite"),
    ("demo-repeat-0", ["demo", "--repeat", "0"], "--repeat"),
    ("eval-workers-0", ["eval-features", "{folder}", "--workers", "0"], "--workers"),
    ("eval-counts-text", ["eval-features", "{folder}", "--counts", "10,x"], "integers"),
    ("eval-star-short", ["eval-features", "{folder}", "--star", "1,2"], "4 integers"),
    ("eval-px-neg", ["eval-features", "{folder}", "--px-per-degree", "-35"], "> 0"),
    ("sim-drive-rate-huge", ["sim", "drive", "square", "--out", "{folder}", "--rate", "1e12"],
     "--rate"),
    ("seed-negative", ["sim", "view", "square", "--out", "{root}/v.png", "--seed", "-1"],
     "--seed"),
    # paths: missing, a file for a folder, a folder for a file, empty
    ("follow-images-missing", ["follow", "--images", "{missing}"], "no such folder"),
    ("follow-images-file", ["follow", "--images", "{file}"], "is a file"),
    ("follow-video-folder", ["follow", "--video", "{folder}"], "is a folder"),
    ("demo-image-missing", ["demo", "--image", "{missing}"], "no such file"),
    ("demo-out-file", ["demo", "--out", "{file}"], "not a folder"),
    ("sim-view-out-folder", ["sim", "view", "square", "--out", "{folder}"], "is a folder"),
    ("replay-overlay-file", ["replay", "--map", "m", "--sim", "square", "--overlay", "{file}"],
     "not a folder"),
    ("teach-jsonl-folder", ["teach", "--map", "m", *SIM, "--jsonl", "{folder}"], "is a folder"),
    ("maps-dir-file", ["maps", "--maps-dir", "{file}"], "not a folder"),
    ("maps-dir-empty", ["maps", "--maps-dir", ""], "empty"),
    ("sim-world-empty", ["replay", "--map", "m", "--sim", ""], "empty"),
    ("eval-dataset-missing", ["eval-features", "{missing}"], "no such folder"),
    ("eval-paths-dataset-file", ["eval-paths", "{file}"], "is a file"),
    # images too small or too large: refused from the header, before decoding
    ("eval-image-1x1", ["eval-features", "{tiny_ds}", "--features", "orb", "--counts", "100"],
     "is 1x1 px"),
    ("eval-image-8000x6000", ["eval-features", "{huge_ds}", "--features", "orb", "--counts",
                              "100"], "is 8000x6000 px; images must be 32 to 4096 px"),
    ("demo-image-huge", ["demo", "--image", "{huge_png}"], "8000x6000"),
    ("demo-image-1x1", ["demo", "--image", "{one_png}"], "1x1"),
    # experiment options: unknown key, wrong type, wrong shape, not KEY=VALUE
    ("set-unknown-key", ["experiment", "indoor", "--set", "foo=1"],
     "experiment indoor has no option 'foo'; it takes algorithm5_only (true or false)"),
    ("set-wrong-type-text", ["experiment", "follow", "--set", 'beta="abc"'],
     "beta must be a number"),
    ("set-wrong-type-number", ["experiment", "follow", "--set", "rate_hz=abc"],
     "rate_hz must be a number"),
    ("set-wrong-shape", ["experiment", "follow", "--set", "size=10"], "size must be 2 integers"),
    ("set-not-finite", ["experiment", "hybrid", "--set", "speed_m_s=inf"], "finite"),
    ("set-not-integer", ["experiment", "hybrid", "--set", "loops=2.5"], "must be an integer"),
    ("set-bool", ["experiment", "hybrid", "--set", "explore=maybe"], "true or false"),
    ("set-object", ["experiment", "follow", "--set", "robot=[1]"], "JSON object"),
    ("set-no-equals", ["experiment", "follow", "--set", "beta"], "KEY=VALUE"),
    ("set-twice", ["experiment", "follow", "--set", "beta=1", "--set", "beta=2"], "twice"),
    ("experiment-unknown", ["experiment", "nope"], "experiment 'nope' is unknown"),
    # names and combinations
    ("teach-map-name", ["teach", "--map", "../x", *SIM], "map name '../x'"),
    ("explore-node-name", ["explore", "--map", "e", "--sim", "square", "--from", "a/b"],
     "--from name 'a/b'"),
    ("sim-and-robot", ["teach", "--map", "m", *SIM, "--robot", "loop://"], "give one"),
    ("unknown-option", ["teach", "--map", "m", *SIM, "--speeed", "1"], "unrecognized"),
    ("missing-required", ["teach", "--sim", "square"], "required: --map"),
    ("bad-choice", ["follow", "--images", "{folder}", "--segmenter", "slic"], "invalid choice"),
]


def _fill(argv: list[str], files: dict[str, str]) -> list[str]:
    return [a.format(**files) for a in argv]


@pytest.mark.parametrize(("argv", "names"), [row[1:] for row in BAD], ids=[row[0] for row in BAD])
def test_bad_input_is_one_line_and_exit_2(argv, names, files, capsys, monkeypatch):
    monkeypatch.setenv("EXANAV_MAPS_DIR", files["maps"])
    assert main(_fill(argv, files)) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("exanav") and names in lines[0], lines[0]


def test_a_robot_that_does_not_answer_is_one_line_naming_the_url(files, capsys, monkeypatch):
    from exanav.robot.errors import NoResponseError

    def silent(args, **options):
        raise NoResponseError("Ping seq=1: no reply in 4 attempt(s) of 50 ms")

    monkeypatch.setattr("exanav.pipeline.cli.plants.open_plant", silent)
    assert main(["follow", "--images", files["folder"], "--robot", "socket://robot:5000"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line == ("exanav follow: error: no reply from the robot at socket://robot:5000 (Ping "
                    "seq=1: no reply in 4 attempt(s) of 50 ms): is it powered and is the URL "
                    "right?")


def test_a_fault_that_is_a_bug_is_one_line_and_exit_1(files, capsys, monkeypatch):
    def broken(args, **options):
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr("exanav.pipeline.cli.plants.open_plant", broken)
    assert main(["follow", "--images", files["folder"], "--robot", "loop://"]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "internal error: ZeroDivisionError" in line and "-v" in line


def _exanav(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "exanav.pipeline", *args], capture_output=True,
                          text=True, timeout=120)


@pytest.mark.parametrize("argv", [
    ["experiment", "indoor", "--set", "foo=1"],
    ["teach", "--map", "m", "--sim", "square", "--auto", "--period", "0"],
    ["firmware-sim", "--socket", "-1"],
], ids=["set-unknown", "period-0", "socket-negative"])
def test_the_installed_command_exits_2_with_one_line(argv):
    done = _exanav(*argv)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_version_and_verbose_after_the_subcommand():
    done = _exanav("--version")
    assert done.returncode == 0 and done.stdout.startswith("exanav ")
    args = build_parser().parse_args(["maps", "-v", "-v"])
    assert args.verbose == 2
    assert build_parser().parse_args(["-v", "maps"]).verbose == 1  # before it still counts


# ------------------------------------------------------------------ typed --set values
def test_every_experiment_declares_its_options():
    for name, exp in registry().items():
        assert exp.parameters, f"experiment {name} declares no --set parameters"
        assert len({p.name for p in exp.parameters}) == len(exp.parameters), name


def test_values_are_parsed_to_the_declared_types():
    from dataclasses import dataclass

    @dataclass
    class Settings:
        rate_hz: float = 4.0
        loops: int = 1
        fast: bool = False
        label: str = "x"
        size: tuple[int, int] = (320, 240)
        names: tuple[str, ...] = ()
        beta: float | None = None
        robot: dict | None = None

    params = parameters_of(Settings)
    got = parse_options(["rate_hz=5", "loops=3", "fast=yes", "label=42", "size=160x120",
                         "names=a,b", "beta=none", 'robot={"k": 1}'], params)
    assert got == {"rate_hz": 5.0, "loops": 3, "fast": True, "label": "42", "size": (160, 120),
                   "names": ("a", "b"), "beta": None, "robot": {"k": 1}}
    assert parse_options(["size=[64, 48]", "beta=0.5", "fast=false"], params) == {
        "size": (64, 48), "beta": 0.5, "fast": False}
    for item, message in [("rate_hz=nan", "finite"), ("loops=true", "integer"),
                          ("size=1,2,3", "2 integers"), ("beta=abc", "number (or none)"),
                          ("robot=3", "JSON object"), ("nope=1", "takes beta (number or none)")]:
        with pytest.raises(ConfigError, match=re.escape(message)):
            parse_options([item], params)


def test_a_custom_parameter_is_used_as_declared():
    param = Parameter("rate_hz", "number or device", lambda t: t if t == "device" else float(t))
    assert parse_options(["rate_hz=device"], [param]) == {"rate_hz": "device"}
    assert parse_options(["rate_hz=2"], [param]) == {"rate_hz": 2.0}


def test_settings_of_checks_the_keys_and_makes_lists_tuples():
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Settings:
        rate_hz: float = 4.0
        straight: tuple[str, ...] = ()

    options = {"rate_hz": 2.0, "straight": ["a", "b"]}
    assert settings_of(Settings, options, tuples=("straight",)) == Settings(2.0, ("a", "b"))
    assert options["straight"] == ["a", "b"]  # the caller's dict is left as it was
    assert settings_of(Settings, {"straight": ["a"]}).straight == ["a"]
    with pytest.raises(ValueError, match=re.escape(
            "unknown option(s) ['nope']; use Settings fields (rate_hz, straight)")):
        settings_of(Settings, {"nope": 1})
