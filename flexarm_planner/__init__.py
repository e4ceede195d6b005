"""flexarm_planner package."""
