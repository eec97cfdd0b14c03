"""``python -m mscript`` is the ``mscript`` command."""

from mscript.cli import main

raise SystemExit(main())
