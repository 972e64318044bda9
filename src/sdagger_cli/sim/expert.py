"""The paper's rule-based expert (section Expert Policy), with a small feedback term.

Steering (Eq. SteeringCommand): alpha, the signed angle between the road tangent at the car (T1)
and the tangent l_ref further along the road (T2). Speed (Eqs. RefDist, SpeedCommand):
V_cruise - beta * k_speed, with beta the unsigned angle between T1 and the tangent T3 at
l_P2 = l_ref * V * k_steering ahead.

Steering is expressed in the paper's units: alpha is the heading change over l_ref metres, so a
command alpha asks for the curvature alpha / l_ref (the env turns it into a wheel angle). Alpha
alone is pure curvature feed-forward: any offset or heading error is never corrected and the car
drifts off. We add the smallest feedback that keeps it on the road:
    steering = alpha - k_lateral * lateral_offset - k_heading * course_error,
where the course error is the angle between the direction of travel and the road tangent.
The course holds the slip from the current wheel angle (the previous executed steering
command), which the policy's camera and speed profile do not show; the named variant
``expert.heading_feedback=body`` feeds back the body heading's error instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sdagger_cli.config.world import ExpertConfig, LabelsConfig
from sdagger_cli.labels import maneuver_class
from sdagger_cli.sim.track import Track


def wrap_angle(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class CarState:
    """What the expert sees: the car's pose, speed, and its projection on the centreline.

    ``course`` is the direction of travel: highway-env's bicycle model moves its centre at the
    slip angle atan(tan(wheel) / 2) to the body heading, so in a turn the two differ.
    """

    x: float
    y: float
    heading: float
    speed: float
    s: float
    lateral: float
    course: float


class Expert:
    """pi*: maps a CarState to (steering [rad, alpha units], target speed [m/s])."""

    def __init__(self, track: Track, cfg: ExpertConfig):
        self.track = track
        self.cfg = cfg

    def feed_forward(self, state: CarState) -> tuple[float, float]:
        """The paper's expert as written: (alpha, V_cruise - beta * k_speed), no feedback.
        Its pair names the state's maneuver class (labels.maneuver_class)."""
        cfg = self.cfg
        road_heading = self.track.heading_at(state.s)
        alpha = wrap_angle(self.track.heading_at(state.s + cfg.l_ref) - road_heading)
        l_p2 = cfg.l_ref * max(state.speed, 0.0) * cfg.k_steering
        beta = abs(wrap_angle(self.track.heading_at(state.s + l_p2) - road_heading))
        return alpha, max(cfg.v_min, cfg.v_cruise - beta * cfg.k_speed)

    def act(self, state: CarState) -> tuple[float, float]:
        return self._with_feedback(state, self.feed_forward(state))

    def maneuver(self, state: CarState, labels: LabelsConfig) -> int:
        """The state's maneuver class (1..6): the road's, by :meth:`feed_forward`."""
        return int(maneuver_class(self.feed_forward(state), labels))

    def act_and_maneuver(self, state: CarState, labels: LabelsConfig):
        """(:meth:`act`, :meth:`maneuver`) from one :meth:`feed_forward` (the evaluation's
        per-state call)."""
        feed_forward = self.feed_forward(state)
        return self._with_feedback(state, feed_forward), int(maneuver_class(feed_forward, labels))

    def _with_feedback(self, state: CarState, feed_forward: tuple[float, float]):
        cfg = self.cfg
        alpha, speed = feed_forward
        heading = state.course if cfg.heading_feedback == "course" else state.heading
        heading_error = wrap_angle(heading - self.track.heading_at(state.s))
        steering = alpha - cfg.k_lateral * state.lateral - cfg.k_heading * heading_error
        return steering, speed
