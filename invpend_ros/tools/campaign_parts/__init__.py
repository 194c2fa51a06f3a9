"""campaign_parts."""
