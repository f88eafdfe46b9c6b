"""Procedural surface colour, Lambertian shading and backdrops.

Albedo is a smooth 3D function of part-local coordinates, so it is glued to the part's surface and
moves with it; it varies in every direction (also around a limb's own axis), which the colour terms
of temporal SFS need.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np


@dataclass(frozen=True)
class Light:
    """Directional light plus ambient: ``albedo * (ambient + diffuse * max(0, n . l))``.

    direction: (3,) towards the light, world coordinates (normalised on use).
    """

    direction: tuple[float, float, float] = (0.3, -0.5, 1.0)
    ambient: float = 0.7
    diffuse: float = 0.35

    def intensity(self, normals: np.ndarray) -> np.ndarray:
        """normals: (N, 3) world unit normals -> (N,) shading factor."""
        l = np.asarray(self.direction, float)
        l = l / np.linalg.norm(l)
        return self.ambient + self.diffuse * np.maximum(normals @ l, 0.0)

    @classmethod
    def from_dict(cls, d: dict) -> Light:
        """The light ``dataclasses.asdict`` wrote (JSON turned its direction tuple into a list)."""
        return cls(**{**d, "direction": tuple(d["direction"])})


#: The studio's ``light`` setting: Lambertian shading (the default ``Light``) or pure albedo, named as
#: ``light_name`` names them (``setting_light``: the light a setting names).
StudioLight = Literal["lambert", "none"]


def light_name(light: Light | None) -> str:
    """The light as the studio's ``light`` setting names it: ``none`` (pure albedo), ``lambert``
    (the default ``Light()``); any other light ``lambert`` with its fields, so that two captures'
    names are equal exactly when their lights are."""
    if light is None:
        return "none"
    if light == Light():
        return "lambert"
    return f"lambert(direction={list(light.direction)}, ambient={light.ambient:g}, diffuse={light.diffuse:g})"


def setting_light(setting: StudioLight) -> Light | None:
    """The light a ``light`` setting names: ``light_name``'s inverse on the settings."""
    for light in (Light(), None):
        if light_name(light) == setting:
            return light
    raise ValueError(f"light {setting!r}: the studio's light settings are {', '.join(get_args(StudioLight))}")


@dataclass(frozen=True, eq=False)
class PartTexture:
    """Two-colour pattern driven by a sum of 3D sinusoids, times a brightness ripple.

    base, accent: (3,) RGB in [0, 1]; waves: (K, 3) wave vectors (rad/m); phases, weights: (K,).
    """

    base: np.ndarray
    accent: np.ndarray
    waves: np.ndarray
    phases: np.ndarray
    weights: np.ndarray
    ripple_wave: np.ndarray
    ripple_phase: float

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """points: (N, 3) part-local -> (N, 3) float64 albedo in [0, 1]."""
        field = np.sin(points @ self.waves.T + self.phases) @ self.weights
        # tanh sharpens the sum into soft stripes/blobs: strong, but smooth, colour edges.
        m = 0.5 + 0.5 * np.tanh(2.5 * field)
        ripple = 1.0 + 0.12 * np.sin(points @ self.ripple_wave + self.ripple_phase)
        rgb = (self.base * (1 - m)[:, None] + self.accent * m[:, None]) * ripple[:, None]
        return np.clip(rgb, 0.0, 1.0)


def _random_wave(rng: np.random.Generator, wavelength: tuple[float, float]) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v) * 2 * np.pi / rng.uniform(*wavelength)


def make_part_textures(n_parts: int, seed: int) -> list[PartTexture]:
    """One texture per part, hues spread around the colour wheel so parts differ from each other."""
    rng = np.random.default_rng([seed, 7711])
    hues = (np.arange(n_parts) / n_parts + rng.uniform(0, 1)) % 1.0
    rng.shuffle(hues)
    textures = []
    for h in hues:
        base = np.array(colorsys.hsv_to_rgb(h, rng.uniform(0.45, 0.7), rng.uniform(0.75, 0.9)))
        accent = np.array(colorsys.hsv_to_rgb((h + rng.uniform(0.12, 0.3)) % 1, rng.uniform(0.6, 0.9), 0.5))
        k = 3
        textures.append(
            PartTexture(
                base=base,
                accent=accent,
                # 6-25 cm wavelengths: several pixels per period at 320x240, yet several periods per limb.
                waves=np.stack([_random_wave(rng, (0.06, 0.25)) for _ in range(k)]),
                phases=rng.uniform(0, 2 * np.pi, k),
                weights=rng.uniform(0.5, 1.0, k),
                ripple_wave=_random_wave(rng, (0.03, 0.08)),
                ripple_phase=float(rng.uniform(0, 2 * np.pi)),
            )
        )
    return textures


def make_background(width: int, height: int, seed: int) -> np.ndarray:
    """(height, width, 3) uint8 backdrop: a vertical gradient with a faint low-frequency pattern.

    Muted and darker than the subject, but not uniform, so colour is no cue to the silhouette.
    """
    rng = np.random.default_rng([seed, 4242])
    y = np.linspace(0.0, 1.0, height)[:, None, None]
    x = np.linspace(0.0, 1.0, width)[None, :, None]
    top = rng.uniform(0.25, 0.45, 3)
    bottom = rng.uniform(0.1, 0.25, 3)
    img = top * (1 - y) + bottom * y + 0.0 * x
    fx, fy = rng.uniform(3, 9, 2)
    px, py = rng.uniform(0, 2 * np.pi, 2)
    pattern = np.sin(2 * np.pi * fx * x + px) * np.sin(2 * np.pi * fy * y + py)
    img = img + 0.05 * pattern * rng.uniform(0.5, 1.0, 3)
    return np.clip(np.round(img * 255), 0, 255).astype(np.uint8)
