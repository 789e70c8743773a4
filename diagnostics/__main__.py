"""``python -m diagnostics NAME ...``."""

from diagnostics.commands import main

main()
