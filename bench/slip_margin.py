"""The slip check's margin: its yaw disagreement in every replay of the faults experiment.

Runs :func:`exanav.pipeline.experiments.faults.run_faults` with
:meth:`exanav.robot.plant.RobotPlant._note_odometry_turn` wrapped, so each cycle's
``yaw_disagreement_deg`` (the camera's turn against the odometry's over the last
``SLIP_WINDOW_S``) is recorded per fault; prints and saves, per fault, the number of
cycles with an estimate, the largest disagreement and the times ``wheel_slip`` was raised.

    .venv/bin/python -m bench.slip_margin --seed 0 --out bench/runs/faults/slip_margin_seed0.json
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from exanav.pipeline.experiments import faults
from exanav.robot import plant as plant_mod
from exanav.robot.plant import SLIP_DEG, RobotPlant


def measure(seed: int, device: str | None = None) -> dict[str, Any]:
    """Run the faults experiment; return each fault's slip-check record.

    Parameters
    ----------
    seed : int
        The experiment's seed.
    device : str, optional
        Warp device of the renderer and kernels.

    Returns
    -------
    dict
        ``{"seed", "slip_deg", "faults": {fault: {"cycles", "estimates", "max_deg",
        "wheel_slip_t"}}}``; ``max_deg`` is None when no cycle had an estimate.
    """
    cycles: dict[str, list[tuple[float, float | None, bool]]] = {}
    current = [""]
    note, replay = RobotPlant._note_odometry_turn, faults.replay_with_fault

    def recording_note(self: RobotPlant, theta: float | None) -> None:
        note(self, theta)
        cycles[current[0]].append((self.clock(), self.yaw_disagreement_deg, self._slipping))

    def naming_replay(fault: str, *args: Any, **kwargs: Any) -> Any:
        current[0] = fault
        cycles[fault] = []
        return replay(fault, *args, **kwargs)

    plant_mod.RobotPlant._note_odometry_turn = recording_note  # type: ignore[method-assign]
    faults.replay_with_fault = naming_replay
    try:
        faults.run_faults(seed=seed, device=device)
    finally:
        plant_mod.RobotPlant._note_odometry_turn = note  # type: ignore[method-assign]
        faults.replay_with_fault = replay
    return {"seed": seed, "slip_deg": SLIP_DEG,
            "faults": {fault: _summary(rows) for fault, rows in cycles.items()}}


def _summary(rows: list[tuple[float, float | None, bool]]) -> dict[str, Any]:
    estimates = [d for _, d, _ in rows if d is not None]
    return {"cycles": len(rows), "estimates": len(estimates),
            "max_deg": round(max(estimates), 3) if estimates else None,
            "wheel_slip_t": [round(t, 3) for t, _, slipping in rows if slipping]}


def main(argv: list[str] | None = None) -> int:
    """Command line: ``--seed``, ``--device``, ``--out FILE``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default=None)
    parser.add_argument("--out", default=None, help="write the JSON here")
    args = parser.parse_args(argv)
    result = measure(args.seed, args.device)
    for fault, row in result["faults"].items():
        print(f"{fault:>20}  {row['estimates']:>4}/{row['cycles']:<4} max {row['max_deg']} deg"
              f"  wheel_slip at {row['wheel_slip_t']}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
            f.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
