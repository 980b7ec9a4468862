"""baselines: SB3-compatible imitation learners."""
