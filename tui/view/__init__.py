"""The Textual side of the TUI: screens, widgets, dialogs (the data layer is next door)."""
