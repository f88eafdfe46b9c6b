"""What the tracker checks of its inputs before trusting a pose: the model's skeleton, the frame
numbering, the subject's presence in the views (issue 10, "bad input")."""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from kinehull.geometry.kinematics import KinematicTree

#: fewest cameras that must see the subject for a frame to get a pose (two rays fix a point)
MIN_VIEWS = 2


def skeleton_mismatch(tree: KinematicTree, expected: KinematicTree) -> str | None:
    """None when ``tree`` has ``expected``'s part and joint names, topology and hinges (sizes
    aside), else what differs, naming the parts and joints."""
    out = []
    for what, have, want in (
        ("parts", tree.part_names, expected.part_names),
        ("joints", tree.joint_names, expected.joint_names),
    ):
        missing, extra = [n for n in want if n not in have], [n for n in have if n not in want]
        if missing or extra:
            out.append(f"{what}: missing {', '.join(missing) or 'none'}; unexpected {', '.join(extra) or 'none'}")
        elif have != want:
            out.append(f"{what} in another order ({', '.join(have)}; expected {', '.join(want)})")
    if not out:
        for j, name in enumerate(tree.joint_names):
            if (tree.parents[j], tree.children[j]) != (expected.parents[j], expected.children[j]):
                out.append(f"joint {name!r} joins other parts")
            if tree.is_hinge[j] != expected.is_hinge[j]:
                out.append(f"joint {name!r} is a {'hinge' if tree.is_hinge[j] else 'ball joint'}, expected otherwise")
    return "; ".join(out) or None


def frame_numbers(names: Sequence[str]) -> np.ndarray | None:
    """(F,) each frame name's last run of digits as a number, or None when some name has none."""
    found = [re.findall(r"\d+", n) for n in names]
    if not all(found):
        return None
    return np.array([int(f[-1]) for f in found], dtype=np.int64)


def frame_gaps(names: Sequence[str]) -> list[str]:
    """One line per place where frame numbers skip (frames missing mid-clip) or do not increase."""
    numbers = frame_numbers(names)
    if numbers is None or len(numbers) < 2:
        return []
    steps = np.diff(numbers)
    usual = int(np.median(steps))
    out = []
    for k in np.flatnonzero(steps != usual):
        a, b = names[k], names[k + 1]
        if steps[k] <= 0 or usual <= 0:
            out.append(f"frames {a} -> {b}: frame numbers do not increase")
        else:
            out.append(f"frames missing between {a} and {b} ({steps[k] // usual - 1} at the clip's step of {usual})")
    return out


def views_of_subject(masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """masks (C, H, W) bool -> seen (C,): the camera sees some silhouette; cut (C,): the silhouette
    touches the image border (the subject is partly outside that view)."""
    seen = masks.any(axis=(1, 2))
    border = (
        masks[:, 0].any(axis=1) | masks[:, -1].any(axis=1) | masks[:, :, 0].any(axis=1) | masks[:, :, -1].any(axis=1)
    )
    return seen, border


def name_frames(names: Sequence[str], flags: np.ndarray, most: int = 8) -> str:
    """The flagged frames as runs, e.g. ``000003-000007, 000012`` (the first ``most`` runs)."""
    idx = np.flatnonzero(flags)
    if len(idx) == 0:
        return ""
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    text = [names[r[0]] if len(r) == 1 else f"{names[r[0]]}-{names[r[-1]]}" for r in runs[:most]]
    return ", ".join(text) + (f" and {len(runs) - most} more runs" if len(runs) > most else "")
