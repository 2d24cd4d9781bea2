"""airground command-line interface: a thin typer adapter over ``pipeline``."""
