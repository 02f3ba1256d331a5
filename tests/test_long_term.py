"""``exanav experiment long-term``: teach under one appearance, replay under another."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from exanav.pipeline.cli import main
from exanav.pipeline.experiments import landmarks
from exanav.pipeline.experiments import long_term as lt
from exanav.robot.types import Pose2D

pytest.importorskip("exanav.robot.sim.simulation")

CI = ["--set", "appearances=summer-noon,winter-snow", "--set", "route_m=2.5",
      "--set", "odometry_only=false"]


@pytest.fixture(scope="module")
def ci_run():
    """The CI-sized experiment through the command line, with the sims and replays it made."""
    mp = pytest.MonkeyPatch()
    sims: list[tuple[int, dict, object]] = []
    replays: list[tuple[object, object, object]] = []

    def spy_sim(world, seed, device, appearance=None, start=None):
        sim = landmarks.make_sim(world, seed, device, appearance, start=start)
        sims.append((seed, dict(appearance or {}), sim))
        return sim

    def spy_replay(sim, route, extractor, config, **kwargs):
        replays.append((sim, extractor, config))
        return landmarks.replay_route(sim, route, extractor, config, **kwargs)

    mp.setattr(lt, "make_sim", spy_sim)
    mp.setattr(lt, "replay_route", spy_replay)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["experiment", "long-term", "--seed", "0", "--device", "cpu", "--json",
                     "-q", *CI])
    mp.undo()
    return code, json.loads(out.getvalue()), sims, replays


def test_ci_sized_experiment_runs_and_has_the_interface_keys(ci_run):
    code, result, _, _ = ci_run
    assert code == 0
    assert result["experiment"] == "long-term"
    assert result["path_length_m"] == pytest.approx(2.5)
    pairs = result["pairs"]
    assert [(p["teach"], p["replay"]) for p in pairs] == [
        ("summer-noon", "winter-snow"), ("winter-snow", "summer-noon")]
    for p in pairs:
        assert {"teach", "replay", "completed", "final_error_m"} <= set(p)
        assert isinstance(p["completed"], bool)
        assert p["final_error_pct"] == pytest.approx(100 * p["final_error_m"] / 2.5)
        assert p["statuses"].get("ok", 0) > 0
        seen = p["matching"]
        assert [s["segment"] for s in seen["segments"]] == [1]  # 2.5 m: one leg
        assert seen["matched_frames"] == p["statuses"].get("ok", 0) + p["lost_frames"]
        assert seen["mean_matches"] > 10 and seen["locked_fraction"] > 0.9
        assert 0 < seen["lateral_max_m"] < 0.3
    # the two maps were taught under their own appearance, each from its own run
    assert set(result["maps"]) == {"summer-noon", "winter-snow"}
    assert all(m["landmarks"] > 50 for m in result["maps"].values())
    assert result["odometry_only"] is None


def test_every_replay_ran_in_the_replay_appearance(ci_run):
    from exanav.robot.sim import Appearance

    _, result, sims, replays = ci_run
    assert len(replays) == len(result["pairs"]) == 2
    for (sim, _, _), pair in zip(replays, result["pairs"], strict=True):
        assert sim.appearance == Appearance(**lt.APPEARANCES[pair["replay"]])
        assert sim.appearance != Appearance(**lt.APPEARANCES[pair["teach"]])
    teach_sims = [s for _, _, s in sims if not any(s is r for r, _, _ in replays)]
    assert [s.appearance for s in teach_sims] == [
        Appearance(**lt.APPEARANCES["summer-noon"]), Appearance(**lt.APPEARANCES["winter-snow"])]
    seeds = [seed for seed, _, _ in sims]
    assert len(set(seeds)) == len(seeds)  # every run its own odometry draw


def test_replays_use_the_product_defaults(ci_run):
    _, result, _, replays = ci_run
    for _, extractor, config in replays:
        assert config == landmarks.replay_config()
        assert extractor.scheme == landmarks.default_extractor().scheme == result["scheme"]


def test_the_appearances_render_differently_at_one_pose():
    frames = lt.render_appearances(pose=Pose2D(14.0, 20.3, 0.1), device="cpu")
    assert list(frames) == list(lt.APPEARANCES)
    names = list(frames)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            diff = np.abs(frames[a].astype(np.int16) - frames[b].astype(np.int16)).mean()
            assert diff > 15.0, (a, b, diff)
    # the season shows: green leaves and lawn in summer, none in winter, orange in autumn
    def share(frame, colour):
        r, g, b = np.moveaxis(frame.astype(np.int16), 2, 0)
        mask = (g > r + 8) & (g > b + 8) if colour == "green" else (r > g + 25) & (g > b)
        return float(mask.mean())

    assert share(frames["summer-noon"], "green") > 0.15 > share(frames["winter-snow"], "green")
    assert share(frames["autumn-afternoon"], "orange") > 0.3 > share(frames["summer-noon"],
                                                                      "orange")


def test_route_waypoints_cuts_the_polyline_at_a_length():
    pts = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 5.0]])
    np.testing.assert_allclose(lt.route_waypoints(pts, 3.0), [[0, 0], [2, 0], [2, 1]])
    np.testing.assert_allclose(lt.route_waypoints(pts, 1.5), [[0, 0], [1.5, 0]])
    np.testing.assert_array_equal(lt.route_waypoints(pts, None), pts)
    np.testing.assert_array_equal(lt.route_waypoints(pts, 9.0), pts)


@pytest.mark.parametrize(("item", "names"), [
    ("appearances=summer-noon,monsoon", "'monsoon' is not one; choose from summer-noon"),
    ("appearances=summer-noon", "at least 2 different appearances"),
    ("appearances=winter-snow,winter-snow", "each once"),
    ("route_m=0.5", "route_m=0.5 must be >= 1 m"),
    ("route_m=abc", "route_m must be a number (or none)"),
    ("max_steps=0", "max_steps=0 must be >= 1"),
    ("max_steps=2.5", "max_steps must be an integer"),
    ("same_appearance=maybe", "true or false"),
    ("seasons=winter", "has no option 'seasons'; it takes appearances"),
], ids=["unknown-appearance", "one-appearance", "repeated", "route-short", "route-text",
        "steps-0", "steps-float", "bool", "unknown-key"])
def test_bad_set_values_are_one_line(item, names, capsys):
    assert main(["experiment", "long-term", "--set", item]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("exanav") and names in lines[0], lines[0]
