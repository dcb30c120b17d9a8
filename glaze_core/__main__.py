"""``python -m glaze_core`` is the ``glaze`` command."""

from .cli import main

main()
