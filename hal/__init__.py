"""softhand: hal."""
