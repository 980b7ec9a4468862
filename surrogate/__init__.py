"""surrogate: DTWIL surrogate-demonstration generation."""
