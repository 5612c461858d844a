"""``python -m asvctl`` runs the command line."""

from .cli import main

main()
