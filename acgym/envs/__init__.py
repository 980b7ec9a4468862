"""Base environments of the ACIL tasks (point maze, robosuite Wipe)."""
