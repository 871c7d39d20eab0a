"""Command-line tools of the analysis package (console scripts declared in pyproject.toml)."""
