"""``python -m highway_crosswalk.cli``: the ``highway-crosswalk`` command."""

from highway_crosswalk.cli.main import main

raise SystemExit(main())
