"""Subcommands of the ``lanenav`` CLI that belong to the core package."""
