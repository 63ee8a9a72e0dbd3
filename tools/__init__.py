"""Log inspection, replay and tuning tools."""
