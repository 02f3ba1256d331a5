"""A short closed-loop hybrid run in the simulator: teach, store, replay (thesis ch. 7)."""

from __future__ import annotations

import pytest

from exanav.pipeline.experiments.hybrid import run_hybrid

pytestmark = pytest.mark.slow


def test_short_hybrid_route_is_taught_and_replayed_from_an_offset_start():
    result = run_hybrid(seed=0, route="spur", loops=1, landmark_only=False,
                        start_right_m=0.3)
    assert result["status"] == "done", result.get("failure")
    (edge,) = result["edges"]
    assert edge["recorded"] == "driven"
    assert edge["length_m"] == pytest.approx(6.0, rel=0.05)  # odometry within 5 %
    # path following took out the 0.3 m offset; landmarks brought it to the taught end
    assert result["loops"][0]["final_error_m"] < 0.1
    assert result["map_bytes"] > 0
