"""The four defensive-escort scenarios as data: parameters and layouts (SPEC §1.2, §1.6).

A scenario is one frozen `ScenarioParams`; the environment core reads it and never branches on
a scenario's name, only on its `behaviour` (how bystanders move) and layout fields.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

from demaddpg.validation import (ANY, COUNT, FINITE_POINTS, NON_NEGATIVE, POSITIVE, UNIT, Rule, check_fields,
                                 closed, integers, one_of)

Point = tuple[float, float]

SCENARIOS = ("random_landmarks", "shopping_mall", "street", "pie_in_the_face")
BEHAVIOURS = ("waypoint", "stream", "attacker")

REFERENCE_BYSTANDERS: tuple[Point, ...] = (
    (-0.1660, 0.4406), (-0.9998, -0.3953), (-0.7065, -0.8153), (-0.6275, -0.3089), (-0.2065, 0.0776),
    (-0.1616, 0.3704), (-0.5911, 0.7562), (-0.9452, 0.3409), (-0.1654, 0.1174), (-0.7192, -0.6038),
)
"""Bystander starts of the authors' always-reseeded scene (SPEC §1.6, `layout="reference"`)."""

REFERENCE_LANDMARKS: tuple[Point, ...] = (
    (0.6015, 0.9365), (-0.3732, 0.3846), (0.7528, 0.7892), (-0.8299, -0.9219), (-0.6603, 0.7563),
    (-0.8033, -0.1578), (0.9158, 0.0663), (0.3838, -0.3690), (0.3730, 0.6693), (-0.9634, 0.5003),
    (0.9777, 0.4963), (-0.4391, 0.5786),
)
"""Random Landmarks' reference landmarks: index 0 is the VIP's goal, 1 its start."""

SHOPS: tuple[Point, ...] = tuple((x, y) for x in (-0.9, 0.9) for y in (-0.9, -0.5, 0.0, 0.5, 0.9))
BUILDINGS: tuple[Point, ...] = tuple((x, -1.0 + 0.25 * i) for x in (-0.9, 0.9) for i in range(10))
ROPES: tuple[Point, ...] = tuple((round(-0.9 + 0.2 * i, 6), y) for y in (0.6, -0.6) for i in range(10))


def observation_size(num_guards: int, num_visible: int) -> int:
    """O of `envs.core.observe`: own velocity and position, the VIP's relative position and velocity
    (8), the M visible bystanders' relative positions and velocities, the other guards' relative positions."""
    return 8 + 4 * num_visible + 2 * (num_guards - 1)


@dataclass(frozen=True)
class ScenarioParams:
    """Every number of one scenario. Any field can be overridden: `make(name, field=value)`."""

    name: str
    """Scenario name (one of `SCENARIOS` for the built-in ones)."""
    behaviour: Literal["waypoint", "stream", "attacker"]
    """How bystanders move: landmark random-waypoint walkers, Vicsek street streams, or one attacker among still bystanders."""
    alpha: float
    """Weight of the global reward in the entangled reward `α r_g + (1 − α) r_l` of single-critic baselines."""
    landmarks: tuple[Point, ...] | None = None
    """Fixed landmark positions; `None` draws `num_landmarks` uniformly in [−1, 1]² every episode."""
    num_landmarks: int = 12
    """Number of landmarks drawn when `landmarks` is `None`."""
    landmarks_collide: bool = False
    """Whether landmarks are solid (Street's buildings)."""
    vip_start: Point | None = None
    """VIP start; `None`: landmark 1."""
    vip_goal: Point | None = None
    """VIP goal; `None`: landmark 0."""
    bystander_start: tuple[Point, ...] | None = None
    """Fixed bystander starts (length `num_bystanders`); `None`: the behaviour's own random or row layout."""
    layout: Literal["random", "reference"] = "random"
    """`reference`: the authors' fixed scene (Random Landmarks and Shopping Mall only)."""
    num_guards: int = 4
    """Number of learned bodyguards N (1..32)."""
    num_bystanders: int = 10
    """Number of scripted bystanders K."""
    num_visible: int = 5
    """Bystanders M nearest the VIP in each guard's observation (lowered to `num_bystanders` when fewer, unless set)."""
    max_steps: int = 25
    """Episode length; the episode ends by truncation."""
    terminate_on_goal: bool = False
    """End the episode (termination) when the VIP is within `arrive_radius` of its goal."""
    guard_size: float = 0.08
    """Bodyguard radius."""
    vip_size: float = 0.05
    """VIP radius."""
    bystander_size: float = 0.05
    """Bystander radius."""
    landmark_size: float = 0.05
    """Landmark radius."""
    guard_sensitivity: float = 5.0
    """Force per unit action: force = sensitivity · clip(u, −1, 1)."""
    guard_start_radius: float = 0.3
    """Guards start on this circle around the VIP at angles 360°·(i+1)/N."""
    vip_force: float = 0.1
    """Magnitude of the VIP's walking force toward its goal."""
    vip_max_speed: float = 1.0
    """VIP speed limit."""
    vip_stop_radius: float = 0.3
    """The VIP stands still while any bystander is within this distance."""
    bystander_max_speed: float = 1.0
    """Bystander speed limit."""
    walker_force: float = 0.1
    """Force of landmark walkers."""
    arrive_radius: float = 0.1
    """A walker (or the VIP) within this distance of its landmark has arrived."""
    walker_freeze_radius: float = 0.3
    """Walkers and the attacker stop while a bodyguard is within this distance."""
    wait_limit: int = 50
    """A walker stopped for more than this many steps heads to its nearest landmark instead."""
    street_force: float = 1.0
    """Force of street walkers."""
    street_neighbour_radius: float = 0.5
    """Vicsek neighbourhood radius (same-stream walkers)."""
    street_noise: float = 0.25
    """Heading noise: rotation by U(−noise, noise) radians."""
    street_freeze_radius: float = 0.1
    """Street walkers stop while a bodyguard is within this distance."""
    attacker_force: float = 2.0
    """Force with which Pie-in-the-Face's attacker charges the VIP."""
    threat_radius: float = 0.4
    """Bystanders farther than this from the VIP pose no threat."""
    occlusion: Literal["center", "body"] = "center"
    """Line-of-sight blocking rule (SPEC §1.3)."""
    band_min: float = 0.2
    """Inner edge of the local-reward band around the VIP (inclusive)."""
    band_max: float = 0.4
    """Outer edge of the local-reward band around the VIP (inclusive)."""
    damping: float = 0.25
    """Velocity damping per step."""
    dt: float = 0.1
    """Integration time step."""
    contact_force: float = 100.0
    """Soft-contact stiffness."""
    contact_margin: float = 1e-3
    """Soft-contact margin."""

    @property
    def obs_dim(self) -> int:
        return observation_size(self.num_guards, self.num_visible)

    @property
    def landmark_count(self) -> int:
        return len(self.landmarks) if self.landmarks is not None else self.num_landmarks

    def validate(self) -> "ScenarioParams":
        """These parameters, checked: every field against its type and `FIELD_RULES`, then the fields together."""
        def bad(msg: str):
            raise ValueError(f"scenario {self.name!r}: {msg}")

        try:
            check_fields(self, FIELD_RULES)
        except ValueError as error:
            bad(str(error))
        if self.num_visible > self.num_bystanders:
            bad(f"num_visible must be in 0..num_bystanders={self.num_bystanders}, got {self.num_visible}")
        if self.landmark_count < 2 and (self.behaviour == "waypoint" or self.vip_start is None or self.vip_goal is None):
            bad("needs at least 2 landmarks (walkers and the landmark-based VIP route use them)")
        if self.bystander_start is not None and len(self.bystander_start) != self.num_bystanders:
            bad(f"bystander_start has {len(self.bystander_start)} positions, expected num_bystanders={self.num_bystanders}")
        if self.band_min > self.band_max:
            bad(f"band_min ({self.band_min}) must be <= band_max ({self.band_max})")
        return self


FIELD_RULES: dict[str, Rule] = {
    "name": ANY, "behaviour": one_of(BEHAVIOURS), "alpha": UNIT, "landmarks": FINITE_POINTS,
    "num_landmarks": NON_NEGATIVE, "landmarks_collide": ANY, "vip_start": FINITE_POINTS, "vip_goal": FINITE_POINTS,
    "bystander_start": FINITE_POINTS, "layout": ANY, "num_guards": integers(1, 32), "num_bystanders": COUNT,
    "num_visible": NON_NEGATIVE, "max_steps": COUNT, "terminate_on_goal": ANY,
    "guard_size": POSITIVE, "vip_size": POSITIVE, "bystander_size": POSITIVE, "landmark_size": POSITIVE,
    "guard_sensitivity": NON_NEGATIVE, "guard_start_radius": NON_NEGATIVE, "vip_force": NON_NEGATIVE,
    "vip_max_speed": POSITIVE, "vip_stop_radius": NON_NEGATIVE, "bystander_max_speed": POSITIVE,
    "walker_force": NON_NEGATIVE, "arrive_radius": NON_NEGATIVE, "walker_freeze_radius": NON_NEGATIVE,
    "wait_limit": NON_NEGATIVE, "street_force": NON_NEGATIVE, "street_neighbour_radius": NON_NEGATIVE,
    "street_noise": closed(0, 3.141593), "street_freeze_radius": NON_NEGATIVE, "attacker_force": NON_NEGATIVE,
    "threat_radius": POSITIVE, "occlusion": ANY, "band_min": NON_NEGATIVE, "band_max": NON_NEGATIVE,
    "damping": UNIT, "dt": POSITIVE, "contact_force": NON_NEGATIVE, "contact_margin": POSITIVE,
}
"""What each field allows beyond its type (a Literal's type is its choices). Sizes, speed limits, dt and the threat
radius are positive; forces, radii and counts of things that may be absent non-negative; α and damping in [0, 1];
positions finite. The bounds of one field by another (num_visible <= num_bystanders, band_min <= band_max) are
checked in `validate`."""


DEFAULTS: dict[str, ScenarioParams] = {
    "random_landmarks": ScenarioParams(name="random_landmarks", behaviour="waypoint", alpha=0.667, num_landmarks=12),
    "shopping_mall": ScenarioParams(
        name="shopping_mall", behaviour="waypoint", alpha=0.8, landmarks=SHOPS, vip_start=(0.0, 1.0), vip_goal=(0.0, -1.0)
    ),
    "street": ScenarioParams(
        name="street", behaviour="stream", alpha=0.714, landmarks=BUILDINGS, landmarks_collide=True,
        vip_start=(0.0, 0.9), vip_goal=(0.0, -0.9),
    ),
    "pie_in_the_face": ScenarioParams(
        name="pie_in_the_face", behaviour="attacker", alpha=0.889, landmarks=ROPES, vip_start=(0.9, 0.0), vip_goal=(-0.9, 0.0)
    ),
}


def _as_points(name: str, value, nesting: int):
    """A list (of lists) of numbers as the tuple (of tuples) of floats a point field holds (ValueError if not)."""
    def point(p):
        if isinstance(p, (str, bytes)) or len(p) != 2 or any(isinstance(c, bool) for c in p):
            raise TypeError
        return (float(p[0]), float(p[1]))

    try:
        return point(value) if nesting == 1 else tuple(point(p) for p in value)
    except (TypeError, ValueError):
        what = "an (x, y) pair of numbers" if nesting == 1 else "a sequence of (x, y) pairs of numbers"
        raise ValueError(f"environment option {name} must be {what}, got {value!r}") from None


def scenario_params(scenario: str, **overrides) -> ScenarioParams:
    """The resolved parameters of `scenario` with `overrides` applied (checked, with clear errors)."""
    if scenario not in DEFAULTS:
        raise ValueError(f"unknown scenario {scenario!r}; valid scenarios: {', '.join(SCENARIOS)}")
    fields = {f.name for f in dataclasses.fields(ScenarioParams)} - {"name"}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"unknown environment option(s) {unknown}; valid options: {', '.join(sorted(fields))}")
    params = DEFAULTS[scenario]
    if overrides.get("layout", params.layout) == "reference":
        if scenario not in ("random_landmarks", "shopping_mall"):
            raise ValueError(f"layout='reference' exists for random_landmarks and shopping_mall only, not {scenario!r}")
        params = dataclasses.replace(params, bystander_start=REFERENCE_BYSTANDERS)
        if scenario == "random_landmarks":
            params = dataclasses.replace(params, landmarks=REFERENCE_LANDMARKS)
    for key, nesting in (("landmarks", 2), ("bystander_start", 2), ("vip_start", 1), ("vip_goal", 1)):
        if overrides.get(key) is not None:
            overrides[key] = _as_points(key, overrides[key], nesting)
    params = dataclasses.replace(params, **overrides)
    if "num_visible" not in overrides and params.num_visible > params.num_bystanders:
        params = dataclasses.replace(params, num_visible=params.num_bystanders)
    return params.validate()
