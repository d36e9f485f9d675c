"""The one folder where the package keeps what it makes once per machine.

The PUMA 560's meshes converted to OBJ (``models.meshes``) and the compiled
per-tick numerics (``core.compiled``) live in sub-folders of
``user_cache_dir()``: ``$SINGULARITY_OSC_CACHE_DIR`` when it is set, else the
platform's user cache folder for ``singularity_osc`` as platformdirs gives it
(on Linux ``$XDG_CACHE_HOME/singularity_osc``, else
``~/.cache/singularity_osc``).
"""

from __future__ import annotations

import os
from pathlib import Path

import platformdirs

ENVIRONMENT_VARIABLE = "SINGULARITY_OSC_CACHE_DIR"


def user_cache_dir() -> Path:
    """``$SINGULARITY_OSC_CACHE_DIR``, else the user cache folder (module
    docstring). Read on every call, so a variable set later is honoured."""
    env = os.environ.get(ENVIRONMENT_VARIABLE)
    if env:
        return Path(env)
    return Path(platformdirs.user_cache_dir("singularity_osc", appauthor=False))
