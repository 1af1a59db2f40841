"""fish_controller package."""
