"""Model-based controllers of drhc-env: the thesis's DRHC algorithms and classic baselines.

They register under the ``drhc_env.controllers`` entry-point group (see ``pyproject.toml``) and
are built with ``drhc_env.make_controller(name, spec, **settings)``.
"""

from __future__ import annotations
