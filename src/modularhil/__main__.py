"""``python -m modularhil`` is the ``modularhil`` command."""

from modularhil.cli import main

main()
