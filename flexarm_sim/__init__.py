"""flexarm_sim package."""
