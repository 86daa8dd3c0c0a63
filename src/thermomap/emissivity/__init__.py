"""emissivity."""
