"""``python -m icarus.cli``: the same as the ``icarus`` command."""

from . import main

main()
