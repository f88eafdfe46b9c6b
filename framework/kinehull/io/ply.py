"""Binary little-endian PLY writing and reading (points with colours, optional polygon faces).

Written here rather than taken from ``plyfile`` because that package is GPL-3.0; numpy structured
arrays make the format a few lines.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_ply(
    path: Path, vertices: np.ndarray, colors: np.ndarray | None = None, faces: np.ndarray | None = None
) -> None:
    """vertices: (N, 3) float; colors: (N, 3) uint8 or None; faces: (M, k) int vertex indices or None."""
    vertices = np.asarray(vertices, dtype=np.float32).reshape(-1, 3)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vert = np.empty(len(vertices), dtype=fields)
    vert["x"], vert["y"], vert["z"] = vertices.T
    if colors is not None:
        c = np.asarray(colors).reshape(-1, 3)
        if len(c) != len(vertices):
            raise ValueError(f"{len(c)} colours for {len(vertices)} vertices")
        vert["red"], vert["green"], vert["blue"] = np.clip(np.rint(c), 0, 255).astype(np.uint8).T
    header = [
        "ply",
        "format binary_little_endian 1.0",
        f"element vertex {len(vert)}",
        *(f"property {'float' if t == '<f4' else 'uchar'} {n}" for n, t in fields),
    ]
    face_bytes = b""
    if faces is not None and len(faces):
        faces = np.asarray(faces, dtype=np.int32)
        k = faces.shape[1]
        rec = np.empty(len(faces), dtype=[("n", "u1"), ("idx", "<i4", (k,))])
        rec["n"], rec["idx"] = k, faces
        header += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
        face_bytes = rec.tobytes()
    header.append("end_header")
    Path(path).write_bytes(("\n".join(header) + "\n").encode() + vert.tobytes() + face_bytes)


def read_ply_vertices(path: Path) -> np.ndarray:
    """(N, 3) float32 vertex positions of a PLY written by ``write_ply``."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    lines = data[:end].decode().splitlines()
    if "format binary_little_endian 1.0" not in lines:
        raise ValueError(f"{path}: only binary little-endian PLY is read")
    n = next(int(line.split()[2]) for line in lines if line.startswith("element vertex"))
    props = []
    for line in lines[lines.index(next(x for x in lines if x.startswith("element vertex"))) + 1 :]:
        if not line.startswith("property"):
            break
        props.append((line.split()[2], "<f4" if line.split()[1] == "float" else "u1"))
    vert = np.frombuffer(data, dtype=props, count=n, offset=end)
    return np.stack([vert["x"], vert["y"], vert["z"]], axis=1)


def voxel_surface_mesh(occupancy: np.ndarray, origin: np.ndarray, voxel_size: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed quad mesh of an occupancy grid's boundary faces.

    occupancy: (nx, ny, nz) bool; origin: (3,) centre of voxel (0,0,0).
    Returns vertices (V, 3) float64 and faces (F, 4) int32, outward-facing.
    """
    occ = np.pad(occupancy, 1)
    quads = []
    # Corner offsets of the face on the +axis side of a voxel, counter-clockwise seen from outside.
    corner_sets = {
        0: [(1, 0, 0), (1, 1, 0), (1, 1, 1), (1, 0, 1)],
        1: [(0, 1, 0), (0, 1, 1), (1, 1, 1), (1, 1, 0)],
        2: [(0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)],
    }
    for axis in range(3):
        for sign in (1, -1):
            neighbour = np.roll(occ, -sign, axis=axis)
            ijk = np.argwhere(occ & ~neighbour) - 1
            corners = np.array(corner_sets[axis])
            if sign < 0:
                corners = corners[::-1].copy()
                corners[:, axis] = 0
            quads.append(ijk[:, None, :] + corners[None])
    allq = np.concatenate(quads) if quads else np.zeros((0, 4, 3), int)
    verts, inverse = np.unique(allq.reshape(-1, 3), axis=0, return_inverse=True)
    positions = np.asarray(origin) + (verts - 0.5) * voxel_size
    return positions, inverse.reshape(-1, 4).astype(np.int32)
