"""fish_observer package."""
