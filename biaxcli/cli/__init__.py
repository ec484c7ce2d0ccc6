"""The thin typer command-line layer; each command lives in its own module."""
