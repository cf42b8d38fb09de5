"""scene layer."""
