"""``python -m comfort_irl.cli``: the ``comfort-irl`` command (the numerics re-exec starts it this way)."""

from . import main

raise SystemExit(main())
