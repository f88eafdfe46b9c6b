"""Joint solver: articulation points (and hinge axes) from two parts' rigid motions (paper §3.3)."""
