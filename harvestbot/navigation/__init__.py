"""navigation layer."""
