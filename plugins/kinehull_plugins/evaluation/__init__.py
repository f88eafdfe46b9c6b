"""Accuracy metrics (motion errors, volume IoU, Chamfer) and an analytic ellipsoid test scene."""

from .metrics import chamfer, motion_errors, occupancy_from_inside, point_errors, surface_points, volume_iou

__all__ = ["chamfer", "motion_errors", "occupancy_from_inside", "point_errors", "surface_points", "volume_iou"]
