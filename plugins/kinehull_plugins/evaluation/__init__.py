"""Accuracy metrics (motion errors, volume IoU, occupancy, Chamfer); test scenes: ``studio.analytic``."""

from .metrics import chamfer, motion_errors, occupancy_from_inside, point_errors, surface_points, volume_iou

__all__ = ["chamfer", "motion_errors", "occupancy_from_inside", "point_errors", "surface_points", "volume_iou"]
