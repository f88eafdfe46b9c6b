"""Hull builders: voxel visual hulls carved from silhouettes."""
