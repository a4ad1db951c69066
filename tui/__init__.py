"""softhand: tui."""
