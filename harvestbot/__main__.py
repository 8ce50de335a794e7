"""``python -m harvestbot`` is the same as the ``harvestbot`` console script."""

from harvestbot.cli import main

raise SystemExit(main())
