"""Readers and writers for on-disk formats (EasyMocap captures, PLY). Pure functions, no framework."""
