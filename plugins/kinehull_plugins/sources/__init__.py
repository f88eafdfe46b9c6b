"""Source stages and dataset readers."""
