"""softhand: vision."""
