"""Pure-numpy geometry used by every stage: cameras, projection, rotations, rigid motions.

Nothing here imports the framework; plugins and tests call these functions on plain arrays.
"""
