"""A synthetic "person": hand proportions, skin and sleeve colours, handedness, eye height.

Proportions follow anthropometric averages (hand length = wrist crease to middle fingertip,
18-20 cm for adults; palm about 0.56 of it; finger segment ratios of the proximal / middle /
distal phalanges about 0.46 / 0.30 / 0.24). Values are drawn per person from `sample_person`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from videodex.data.trajectory import HandSide
from videodex.errors import VideodexError

# skin tones, linear RGB (light to dark), a small palette blended per person
SKIN_TONES = np.array(
    [
        [0.95, 0.80, 0.70],
        [0.90, 0.70, 0.58],
        [0.78, 0.57, 0.44],
        [0.62, 0.43, 0.31],
        [0.45, 0.30, 0.21],
        [0.32, 0.21, 0.15],
    ]
)


class PersonError(VideodexError, ValueError):
    """Proportions outside the human range the renderer supports."""


@dataclasses.dataclass(frozen=True)
class Person:
    """hand_length: m, wrist crease to middle fingertip; palm_ratio: palm length / hand
    length; width_ratio: palm width (index to pinky MCP) / hand length; finger_radius: m at the
    proximal phalanx; skin, sleeve: RGB in [0, 1]; side: the acting hand; eye_height: m above
    the floor; forearm_length, upper_arm_length: m."""

    hand_length: float = 0.19
    palm_ratio: float = 0.56
    width_ratio: float = 0.44
    finger_radius: float = 0.0095
    skin: tuple[float, float, float] = (0.78, 0.57, 0.44)
    sleeve: tuple[float, float, float] = (0.2, 0.3, 0.6)
    side: HandSide = HandSide.RIGHT
    eye_height: float = 1.58
    forearm_length: float = 0.26
    upper_arm_length: float = 0.30

    def __post_init__(self) -> None:
        object.__setattr__(self, "side", HandSide(self.side))
        if not 0.15 <= self.hand_length <= 0.23:
            raise PersonError(f"hand_length {self.hand_length} m outside [0.15, 0.23]")
        if not 0.45 <= self.palm_ratio <= 0.65:
            raise PersonError(f"palm_ratio {self.palm_ratio} outside [0.45, 0.65]")
        if not 1.2 <= self.eye_height <= 1.9:
            raise PersonError(f"eye_height {self.eye_height} m outside [1.2, 1.9]")

    @property
    def palm_length(self) -> float:
        return self.hand_length * self.palm_ratio

    @property
    def palm_width(self) -> float:
        return self.hand_length * self.width_ratio

    @property
    def mirror(self) -> float:
        """+1 for a right hand, -1 for a left hand (the lateral axis is mirrored)."""
        return 1.0 if self.side is HandSide.RIGHT else -1.0


def sample_person(rng: np.random.Generator, side: HandSide | str | None = None) -> Person:
    """A random adult: hand length 18-20 cm, proportions, skin tone, clothes, eye height.
    side: None draws the right hand 85 % of the time (most EPIC participants act right-handed)."""
    if side is None:
        side = HandSide.RIGHT if rng.random() < 0.85 else HandSide.LEFT
    w = rng.dirichlet(np.ones(2))
    k = int(rng.integers(0, len(SKIN_TONES) - 1))
    skin = w[0] * SKIN_TONES[k] + w[1] * SKIN_TONES[k + 1]
    skin = np.clip(skin * rng.uniform(0.92, 1.05), 0, 1)
    sleeve = rng.uniform(0.05, 0.9, 3)
    if np.linalg.norm(sleeve - skin) < 0.35:  # keep the sleeve distinct from the skin
        sleeve = 1.0 - sleeve
    hand_length = float(rng.uniform(0.18, 0.20))
    return Person(
        hand_length=hand_length,
        palm_ratio=float(rng.uniform(0.54, 0.58)),
        width_ratio=float(rng.uniform(0.42, 0.47)),
        finger_radius=float(rng.uniform(0.0085, 0.0105)) * hand_length / 0.19,
        skin=tuple(float(x) for x in skin),
        sleeve=tuple(float(x) for x in sleeve),
        side=HandSide(side),
        eye_height=float(rng.uniform(1.48, 1.68)),
        forearm_length=float(rng.uniform(0.24, 0.28)),
        upper_arm_length=float(rng.uniform(0.28, 0.33)),
    )
