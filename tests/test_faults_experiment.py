"""The faults experiment end to end (a taught route, replays under faults) and the soak."""

from __future__ import annotations

import json

import pytest

from bench.soak import soak
from exanav.pipeline.cli import main
from exanav.pipeline.experiments import registry
from exanav.pipeline.experiments.faults import FAULTS, FaultSettings, run_faults

pytestmark = pytest.mark.slow

FIELDS = {"fault", "completed", "final_error_m", "max_unsafe_drive_s", "status_seen"}


def test_the_experiment_replays_the_route_under_each_fault_and_reports_the_fields():
    result = run_faults(seed=0, faults=("none", "link_outage"))
    assert result["experiment"] == "faults" and result["route"] == "spur"
    none, outage = result["faults"]
    assert FIELDS <= set(none) and FIELDS <= set(outage)
    assert none["fault"] == "none" and none["completed"] and not none["status_seen"]
    assert none["final_error_m"] < 0.1 and none["max_unsafe_drive_s"] == 0.0
    assert outage["completed"] and outage["status_seen"]
    assert 0.0 < outage["max_unsafe_drive_s"] <= 0.3
    assert outage["detail"]["board_watchdog_trips"] >= 1
    json.dumps(result, allow_nan=False)  # plain JSON


def test_settings_and_the_cli_refuse_unknown_faults(capsys):
    assert "faults" in registry()
    with pytest.raises(ValueError, match="choose from none, dropped_frames"):
        FaultSettings(faults=("meteor",))
    with pytest.raises(ValueError, match="outage_s=0 must be a number > 0"):
        FaultSettings(outage_s=0)
    assert FaultSettings().faults == FAULTS
    assert main(["experiment", "faults", "--set", 'faults=["meteor"]']) == 2
    err = capsys.readouterr().err
    assert "meteor" in err and "choose from" in err and len(err.strip().splitlines()) == 1


def test_a_short_soak_grows_nothing():
    """Memory, files and threads only: latency drift is the benchmark's to report (a
    loaded machine moves cycle times), never a test's to assert."""
    result = soak(1.0, sample_s=15.0)
    verdict = result["verdict"]
    assert result["stop_reason"] == "time" and verdict["ran_to_the_end"], result["growth"]
    assert verdict["heap"] and verdict["rss"] and verdict["fds"], result["growth"]
    assert [s["t_s"] for s in result["samples"]] == [15.0, 30.0, 45.0, 60.0]
    assert result["growth"]["fds"] == 0 and result["growth"]["threads"] == 0
    assert result["growth"]["heap_mb"] < 1.0
    assert all(s["cycle_ms_median"] > 0 for s in result["samples"])
    assert result["samples"][-1]["frames"] == 300  # 60 s at 5 Hz


def test_a_robot_carried_away_on_a_path_edge_stops_at_the_open_area_and_says_why():
    """The follower finds a path again and drives the edge's length; the plaza's first
    frames then match its map on a few per cent of the landmarks: stop, not "done"."""
    result = run_faults(seed=0, faults=("kidnapped_on_edge",))
    (entry,) = result["faults"]
    assert not entry["completed"] and entry["status_seen"]
    assert entry["stop_reason"] == "failed" and entry["max_unsafe_drive_s"] == 0.0
    assert "entered where its map does not match" in entry["detail"]["failure"]
