"""netns_parts."""
