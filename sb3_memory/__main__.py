"""``python -m sb3_memory``: the ``sb3-memory`` command (:mod:`sb3_memory.cli`)."""

from sb3_memory.cli import main

raise SystemExit(main())
