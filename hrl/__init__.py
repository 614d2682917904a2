"""hrl package."""
