"""``python -m shmtf.tools.dump``: the same as the ``shmtf-dump`` console script."""

from __future__ import annotations

from shmtf.tools.dump.cli import main

raise SystemExit(main())
