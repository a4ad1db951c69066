"""The TUI's screens: the live view, the trial picker and the dialogs."""
