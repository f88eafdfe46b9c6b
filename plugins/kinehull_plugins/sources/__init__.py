"""Silhouette sources: multi-view sequences from disk or from the synthetic studio."""
