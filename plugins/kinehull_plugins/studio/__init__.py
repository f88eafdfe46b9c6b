"""Synthetic capture studio: an analytic articulated human, ring rigs, an exact ray caster,
motions (turntable, single-joint exercises, BVH retargeting), capture noise and a dataset writer.

Import the submodules you need (``from kinehull_plugins.studio.render import render_frame``);
this package imports nothing heavy on its own.
"""

__all__: list[str] = []
