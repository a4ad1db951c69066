"""The TUI's widgets: the state banner, the channel table, the figures panels and the trial preview."""
