"""Exporters: write artifacts to files users open elsewhere."""
