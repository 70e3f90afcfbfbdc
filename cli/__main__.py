"""`python -m cli` runs the flatcell command."""

from cli.main import app

app()
