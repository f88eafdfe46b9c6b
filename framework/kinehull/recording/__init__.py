"""Recorders: MCAP (the source of truth for review and replay) and rerun (for looking)."""
