"""plant_io."""
