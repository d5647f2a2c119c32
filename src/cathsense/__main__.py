"""python -m cathsense."""

from cathsense.cli.main import main

main()
