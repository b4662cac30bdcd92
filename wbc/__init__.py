"""wbc package."""
