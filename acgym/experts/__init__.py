"""Expert policies and demonstration collection for the four base environments."""
