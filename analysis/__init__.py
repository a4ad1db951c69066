"""softhand: analysis."""
