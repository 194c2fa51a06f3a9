"""harness_parts."""
