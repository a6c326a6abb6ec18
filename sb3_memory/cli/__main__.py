"""``python -m sb3_memory.cli``: the ``sb3-memory`` command, as ``python -m sb3_memory``."""

from sb3_memory.cli import main

raise SystemExit(main())
