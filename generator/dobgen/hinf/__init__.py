"""hinf."""
