"""``python -m drhc_env`` runs ``drhc-bench``."""

from __future__ import annotations

import sys

from drhc_env.cli import main

sys.exit(main())
