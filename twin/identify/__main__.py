"""``python -m twin.identify``: the identification command (``twin.identify.cli``)."""

from twin.identify.cli import main

main()
