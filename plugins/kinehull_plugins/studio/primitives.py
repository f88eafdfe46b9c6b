"""Smooth closed primitives with closed-form ray intersection: capsules and ellipsoids.

All methods work on plain arrays in the primitive's own coordinate frame; ``transformed`` moves a
primitive by a rigid 4x4 motion, so the renderer can bring every primitive into camera coordinates
once per view and intersect rays that all start at the camera centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# A ray that starts this close to (or inside) a surface is treated as a miss: camera centres are far
# outside the subject, so hits at t <= 0 only come from rounding.
_T_MIN = 1e-9


@dataclass(frozen=True, eq=False)
class Capsule:
    """Segment ``p0 -> p1`` swept by a sphere of ``radius``.

    p0, p1: (3,) float64 end points; radius: metres.
    """

    p0: np.ndarray
    p1: np.ndarray
    radius: float

    @property
    def axis(self) -> np.ndarray:
        """(3,) unit vector from p0 to p1."""
        v = np.asarray(self.p1, float) - np.asarray(self.p0, float)
        return v / np.linalg.norm(v)

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.asarray(self.p1, float) - np.asarray(self.p0, float)))

    def transformed(self, M: np.ndarray) -> Capsule:
        """The capsule moved by the rigid motion M: (4, 4)."""
        R, t = M[:3, :3], M[:3, 3]
        return Capsule(R @ self.p0 + t, R @ self.p1 + t, self.radius)

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        """(centre (3,), radius) of a sphere containing the capsule."""
        return 0.5 * (np.asarray(self.p0) + self.p1), 0.5 * self.length + self.radius

    def lowest_z(self, M: np.ndarray) -> np.ndarray:
        """M: (F, 4, 4) motions -> (F,) smallest world z of the moved surface."""
        z0 = M[:, 2, :3] @ self.p0 + M[:, 2, 3]
        z1 = M[:, 2, :3] @ self.p1 + M[:, 2, 3]
        return np.minimum(z0, z1) - self.radius

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """origin: (3,), dirs: (N, 3) unit -> (N,) distance to the first hit, inf where missed.

        The origin must lie outside the capsule (a camera centre does).
        """
        a, L, r = self.axis, self.length, self.radius
        w = origin - self.p0
        wa = float(w @ a)
        # Only two dot products per ray are needed: d.w and d.a (everything else is per capsule).
        dw, da = np.moveaxis(dirs @ np.stack([w, a], axis=1), -1, 0)
        ww = float(w @ w)
        t = np.full(dw.shape, np.inf)
        # Cylinder body: |w_perp + t d_perp|^2 = r^2, with the hit's axial coordinate in [0, L].
        A = 1.0 - da * da
        B = dw - da * wa
        C = ww - wa * wa - r * r
        disc = B * B - A * C
        with np.errstate(invalid="ignore", divide="ignore"):
            tc = (-B - np.sqrt(disc)) / A
            s = wa + tc * da
            ok = (disc >= 0) & (A > 1e-12) & (tc > _T_MIN) & (s >= 0) & (s <= L)
        t[ok] = tc[ok]
        # End spheres at p0 (w) and p1 (w - L a).
        for b, c in ((dw, ww - r * r), (dw - L * da, ww - 2 * L * wa + L * L - r * r)):
            disc = b * b - c
            with np.errstate(invalid="ignore"):
                ts = -b - np.sqrt(disc)
            ok = (disc >= 0) & (ts > _T_MIN) & (ts < t)
            t[ok] = ts[ok]
        return t

    def normals(self, points: np.ndarray) -> np.ndarray:
        """points: (N, 3) on the surface -> (N, 3) outward unit normals."""
        a = self.axis
        s = np.clip((points - self.p0) @ a, 0.0, self.length)
        n = points - (self.p0 + s[:, None] * a)
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)

    def implicit(self, points: np.ndarray) -> np.ndarray:
        """points: (N, 3) -> (N,) signed distance to the surface (negative inside)."""
        a = self.axis
        s = np.clip((points - self.p0) @ a, 0.0, self.length)
        return np.linalg.norm(points - (self.p0 + s[:, None] * a), axis=1) - self.radius

    def area(self) -> float:
        return 2 * np.pi * self.radius * self.length + 4 * np.pi * self.radius**2

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """n points uniform over the surface area -> (points (n, 3), normals (n, 3))."""
        a = self.axis
        # Any two unit vectors orthogonal to the axis span the cross-sections.
        u = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        u /= np.linalg.norm(u)
        v = np.cross(a, u)
        r, L = self.radius, self.length
        on_body = rng.random(n) < (2 * np.pi * r * L) / self.area()
        phi = rng.uniform(0, 2 * np.pi, n)
        radial = np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v
        # Body: uniform in axial position and angle. Caps: uniform directions on a sphere, each
        # kept on the hemisphere facing away from the segment.
        sph = rng.normal(size=(n, 3))
        sph /= np.linalg.norm(sph, axis=1, keepdims=True)
        along = sph @ a
        at_p1 = along > 0
        centre = np.where(at_p1[:, None], self.p1, self.p0)
        normals = np.where(on_body[:, None], radial, sph)
        base = np.where(on_body[:, None], self.p0 + rng.uniform(0, L, n)[:, None] * a, centre)
        return base + r * normals, normals


@dataclass(frozen=True, eq=False)
class Ellipsoid:
    """Ellipsoid ``{c + E (radii * u) : |u| = 1}``.

    centre: (3,); axes: (3, 3) rotation whose columns are the principal axes; radii: (3,) semi-axes.
    """

    centre: np.ndarray
    axes: np.ndarray
    radii: np.ndarray

    def transformed(self, M: np.ndarray) -> Ellipsoid:
        """The ellipsoid moved by the rigid motion M: (4, 4)."""
        R, t = M[:3, :3], M[:3, 3]
        return Ellipsoid(R @ self.centre + t, R @ self.axes, np.asarray(self.radii, float))

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        """(centre (3,), radius) of a sphere containing the ellipsoid."""
        return np.asarray(self.centre, float), float(np.max(self.radii))

    def lowest_z(self, M: np.ndarray) -> np.ndarray:
        """M: (F, 4, 4) motions -> (F,) smallest world z of the moved surface."""
        zc = M[:, 2, :3] @ self.centre + M[:, 2, 3]
        row = (M[:, 2, :3] @ self.axes) * np.asarray(self.radii, float)  # world-z row of the axes
        return zc - np.linalg.norm(row, axis=1)

    def _to_unit(self) -> np.ndarray:
        # Maps world offsets to the unit-sphere frame: u = diag(1/radii) E^T (x - c).
        return self.axes / np.asarray(self.radii, float)[None, :]

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """origin: (3,), dirs: (N, 3) unit -> (N,) distance to the first hit, inf where missed."""
        S = self._to_unit()
        o = (origin - self.centre) @ S  # (3,)
        d = dirs @ S  # (N, 3), not unit: t stays the distance along the unit world ray
        a = np.einsum("...i,...i->...", d, d)
        b = d @ o
        c = float(o @ o) - 1.0
        disc = b * b - a * c
        with np.errstate(invalid="ignore"):
            t = (-b - np.sqrt(disc)) / a
        return np.where((disc >= 0) & (t > _T_MIN), t, np.inf)

    def normals(self, points: np.ndarray) -> np.ndarray:
        """points: (N, 3) on the surface -> (N, 3) outward unit normals (gradient of the implicit)."""
        S = self._to_unit()
        g = ((points - self.centre) @ S / np.asarray(self.radii, float)) @ self.axes.T
        return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)

    def implicit(self, points: np.ndarray) -> np.ndarray:
        """points: (N, 3) -> (N,) ``(|u| - 1) * min(radii)``: negative inside, ~metres near the surface."""
        u = (points - self.centre) @ self._to_unit()
        return (np.linalg.norm(u, axis=1) - 1.0) * float(np.min(self.radii))

    def area(self) -> float:
        a, b, c = self.radii
        p = 1.6075  # Knud Thomsen's approximation, within ~1 %
        return float(4 * np.pi * (((a * b) ** p + (a * c) ** p + (b * c) ** p) / 3) ** (1 / p))

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """n surface points (area-weighted by rejection) -> (points (n, 3), normals (n, 3))."""
        r = np.asarray(self.radii, float)
        # Rejection on the local area element |grad| keeps the density uniform per unit area.
        u = rng.normal(size=(4 * n + 16, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        g = np.linalg.norm(u / r * np.prod(r), axis=1)
        keep = rng.random(len(u)) * g.max() < g
        u = u[keep][:n]
        while len(u) < n:  # rare: top up with unweighted samples
            extra = rng.normal(size=(n - len(u), 3))
            u = np.vstack([u, extra / np.linalg.norm(extra, axis=1, keepdims=True)])
        pts = self.centre + (u * r) @ self.axes.T
        return pts, self.normals(pts)


Primitive = Capsule | Ellipsoid
