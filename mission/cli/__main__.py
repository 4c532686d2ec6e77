"""``python -m mission.cli``: the ``phantom`` command."""

from mission.cli import main

raise SystemExit(main())
