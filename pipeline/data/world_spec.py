"""What a shapes-world video is (docs/design.md §5): the shapes and colours an object can have, each object's
per-frame similarity transform (`WorldObject`) and a video's objects and motion program (`VideoSpec`); the
generator and renderer (world.py) and the world's language (world_qa.py) both read it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CATEGORIES = ("circle", "square", "triangle", "star", "cross", "heart")  # no diamond: a turned square is one
COLORS = {
    "red": (220, 50, 50), "green": (50, 175, 70), "blue": (50, 95, 225),
    "yellow": (235, 210, 50), "purple": (150, 70, 205), "orange": (245, 135, 30),
}


# ------------------------------------------------------------------------------ shapes

def _star_vertices(points: int = 5, inner: float = 0.45) -> np.ndarray:
    ang = -np.pi / 2 + np.arange(2 * points + 1) * np.pi / points
    rad = np.where(np.arange(2 * points + 1) % 2 == 0, 1.0, inner)
    return np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)


_STAR = _star_vertices()
_TRIANGLE_DIRS = np.array([[np.cos(a), np.sin(a)] for a in np.deg2rad([-90.0, 30.0, 150.0])])


def shape_inside(category: str, vx: np.ndarray, vy: np.ndarray) -> np.ndarray:
    """Membership of unit-shape coordinates (image axes: y points down); upright, each fits [-1, 1]²."""
    if category == "circle":
        return vx**2 + vy**2 <= 1.0
    if category == "square":
        return np.maximum(np.abs(vx), np.abs(vy)) <= 0.8
    if category == "triangle":  # equilateral, circumradius 1.1, shifted so its box is centred on the origin
        wx, wy = vx / 1.1, (vy - 0.275) / 1.1
        return np.max([-(d[0] * wx + d[1] * wy) for d in _TRIANGLE_DIRS], axis=0) <= 0.5
    if category == "star":  # the star is star-shaped from its centre: test the edge of the angular sector
        k = np.floor((np.arctan2(vy, vx) + np.pi / 2) / (np.pi / 5)).astype(int) % 10
        a, b = _STAR[k], _STAR[k + 1]
        cross = (b[..., 0] - a[..., 0]) * (vy - a[..., 1]) - (b[..., 1] - a[..., 1]) * (vx - a[..., 0])
        return cross >= 0.0  # vertices run clockwise on screen, the inside lies to the left of each edge
    if category == "cross":
        ax, ay = np.abs(vx), np.abs(vy)
        return ((ax <= 0.9) & (ay <= 0.32)) | ((ax <= 0.32) & (ay <= 0.9))
    if category == "heart":  # the implicit heart (x² + y² − 1)³ − x²y³ ≤ 0, y up
        x, y = 1.2 * vx, -1.2 * vy + 0.1
        return (x**2 + y**2 - 1.0) ** 3 - x**2 * y**3 <= 0.0
    raise ValueError(f"unknown category {category!r}")


# ------------------------------------------------------------------------------ objects

@dataclass
class WorldObject:
    """One object and its per-frame similarity transform (centre, scale, angle) and presence."""

    object_id: int
    category: str
    color: str
    radius: float              # pixels per unit-shape length at scale 1
    z: int                     # fixed draw order: higher is in front
    pattern: np.ndarray        # (4,) wave numbers (per unit length) and phases of the texture
    centre: np.ndarray         # (T, 2) x, y in pixels
    scale: np.ndarray          # (T,)
    angle: np.ndarray          # (T,) radians, clockwise on screen
    present: np.ndarray        # (T,) bool: False before an `appear` and after a `disappear`

    @property
    def name(self) -> str:
        return f"{self.color} {self.category}"

    def to_unit(self, t: int, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """T_t^{-1}: image point -> unit-shape coordinates."""
        dx, dy = px - self.centre[t, 0], py - self.centre[t, 1]
        c, s = np.cos(self.angle[t]), np.sin(self.angle[t])
        k = self.scale[t] * self.radius
        return (c * dx + s * dy) / k, (-s * dx + c * dy) / k

    def inside(self, t: int, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        if not self.present[t]:
            return np.zeros(np.shape(px), bool)
        return shape_inside(self.category, *self.to_unit(t, px, py))

    def move(self, t: int, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """T_{t+1}(T_t^{-1}(p)): where the object point at p in frame t lies in frame t + 1."""
        ratio = self.scale[t + 1] / self.scale[t]
        da = self.angle[t + 1] - self.angle[t]
        c, s = np.cos(da), np.sin(da)
        dx, dy = px - self.centre[t, 0], py - self.centre[t, 1]
        return (self.centre[t + 1, 0] + ratio * (c * dx - s * dy),
                self.centre[t + 1, 1] + ratio * (s * dx + c * dy))

    def colour(self, vx: np.ndarray, vy: np.ndarray) -> np.ndarray:
        """A smooth pattern in object coordinates, so flow is observable inside the object."""
        a, b, p1, p2 = self.pattern
        m = 0.8 + 0.2 * np.sin(a * vx + p1) * np.sin(b * vy + p2)
        return m[..., None] * np.asarray(COLORS[self.color], float)


@dataclass
class VideoSpec:
    """One video as drawn from its seed: split, motion program, actor (and swap partner), objects, background."""

    video_id: str
    seed: int
    split: str
    motion: str
    actor: int                 # object_id the motion program applies to
    partner: int | None        # the other object of a `swap`
    objects: list[WorldObject]
    background: np.ndarray     # (H, W, 3) float, static
