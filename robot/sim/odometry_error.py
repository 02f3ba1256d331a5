"""Seeded odometry error model of a small tracked (skid-steer) robot.

The encoders measure how far each sprocket turned; the ground sees something else. Three
effects separate them (Borenstein and Feng's systematic/non-systematic split):

* **wheel-radius mismatch** (systematic, drawn once per run): the effective radius of
  each track differs from the nominal one by a common part (surface, track tension)
  and a left/right part (which makes a straight drive curve);
* **random slip** (non-systematic): each track's ground travel gets zero-mean noise
  whose variance grows with the distance it rolled;
* **turn-on-the-spot error** (systematic + random): a skid-steer robot skids when it
  turns, so it rotates less than its encoders predict by a per-run fraction, plus noise
  whose variance grows with the angle turned.

:class:`OdometryErrorProcess` maps encoder travel increments to true ground increments;
the simulator integrates the latter into the true pose and feeds the encoder counts to
:class:`exanav.robot.odometry.Odometry` for the estimate.

References
----------
J. Borenstein and L. Feng, "Measurement and correction of systematic odometry errors
in mobile robots", IEEE Trans. Robotics and Automation 12(6), 1996.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["OdometryErrorDraw", "OdometryErrorModel", "OdometryErrorProcess"]


@dataclass(frozen=True)
class OdometryErrorModel:
    """Parameters of the odometry error (relative errors are fractions, not percent).

    Attributes
    ----------
    scale_bias : float
        Mean common radius error: ground travel = encoder travel x (1 + scale).
    scale_sigma : float
        Standard deviation of the common radius error, drawn once per run.
    differential_sigma : float
        Standard deviation of each track's own radius error, drawn once per run.
    slip_sigma : float
        Random slip [sqrt(m)]: each track's ground travel gets N(0, slip_sigma**2 * |d|)
        noise for a roll of ``|d|`` metres.
    turn_slip_mean, turn_slip_sigma : float
        Skid while turning: true rotation = (1 - s) x rotation implied by the tracks,
        ``s ~ N(turn_slip_mean, turn_slip_sigma**2)`` drawn once per run.
    turn_noise : float
        Random rotation error [sqrt(rad)]: N(0, turn_noise**2 * |dtheta|) per increment.

    Notes
    -----
    The defaults give a few percent of the distance travelled, most of it from turns:
    a 90 degree turn loses 4.5 degrees on average (sd 0.9 degrees from the per-run draw,
    0.7 degrees from noise), a straight 10 m drive ends about 12 cm long or short (the
    per-run scale error) and 5 cm to the side (radius mismatch and slip). Slip acts on
    each track separately, so with the ExaBot's 0.19 m track even small slip noise
    becomes heading noise: 0.001 sqrt(m) gives 0.4 degrees per sqrt(m) driven.
    """

    scale_bias: float = 0.0
    scale_sigma: float = 0.012
    differential_sigma: float = 0.0005
    slip_sigma: float = 0.001
    turn_slip_mean: float = 0.05
    turn_slip_sigma: float = 0.01
    turn_noise: float = 0.01

    def __post_init__(self) -> None:
        for name in ("scale_sigma", "differential_sigma", "slip_sigma", "turn_slip_sigma",
                     "turn_noise"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"OdometryErrorModel.{name}={v!r} must be finite and >= 0")
        for name in ("scale_bias", "turn_slip_mean"):
            v = getattr(self, name)
            if not (math.isfinite(v) and -0.5 < v < 0.5):
                raise ValueError(f"OdometryErrorModel.{name}={v!r} must be in (-0.5, 0.5)")

    @classmethod
    def perfect(cls) -> OdometryErrorModel:
        """No error at all: the odometry follows the true pose (up to encoder quantisation)."""
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def sample(self, rng: np.random.Generator) -> OdometryErrorDraw:
        """Draw the per-run systematic errors."""
        common = self.scale_bias + self.scale_sigma * rng.standard_normal()
        left = common + self.differential_sigma * rng.standard_normal()
        right = common + self.differential_sigma * rng.standard_normal()
        turn = self.turn_slip_mean + self.turn_slip_sigma * rng.standard_normal()
        return OdometryErrorDraw(float(left), float(right), float(np.clip(turn, -0.5, 0.5)))


@dataclass(frozen=True)
class OdometryErrorDraw:
    """One run's systematic errors: left/right radius errors and the turn slip fraction."""

    left_scale: float
    right_scale: float
    turn_slip: float


class OdometryErrorProcess:
    """Turn encoder travel increments into true ground increments for one run.

    Parameters
    ----------
    model : OdometryErrorModel
    rng : numpy.random.Generator
        Seeded source; the systematic draw is taken at construction.
    """

    def __init__(self, model: OdometryErrorModel, rng: np.random.Generator) -> None:
        self.model = model
        self.rng = rng
        self.draw = model.sample(rng)

    def ground_motion(
        self, d_left_m: float, d_right_m: float, track_m: float
    ) -> tuple[float, float]:
        """Return the true ground travel of the tracks for encoder-measured increments.

        Parameters
        ----------
        d_left_m, d_right_m : float
            How far each track's sprocket rolled in this increment [m] (signed).
        track_m : float
            Nominal track width [m] (the odometry's).

        Returns
        -------
        (d_left_m, d_right_m) : tuple of float
            Ground travel to integrate with ``exanav.robot.odometry.integrate(..., track_m)``.
        """
        m, dr = self.model, self.draw
        gl = d_left_m * (1.0 + dr.left_scale)
        gr = d_right_m * (1.0 + dr.right_scale)
        if m.slip_sigma > 0:
            gl += m.slip_sigma * math.sqrt(abs(d_left_m)) * self.rng.standard_normal()
            gr += m.slip_sigma * math.sqrt(abs(d_right_m)) * self.rng.standard_normal()
        ds = 0.5 * (gl + gr)
        dtheta = (gr - gl) / track_m
        dtheta_true = dtheta * (1.0 - dr.turn_slip)
        if m.turn_noise > 0:
            dtheta_true += m.turn_noise * math.sqrt(abs(dtheta)) * self.rng.standard_normal()
        half = 0.5 * dtheta_true * track_m
        return ds - half, ds + half
