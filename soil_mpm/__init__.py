"""soil_mpm package."""
