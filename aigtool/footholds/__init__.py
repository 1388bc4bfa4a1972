"""footholds."""
