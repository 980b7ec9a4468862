"""surrogate: DTWIL surrogate-demonstration generation on any action-constrained env.

* :class:`DTWIL` (:mod:`surrogate.dtwil`): Algorithm 1 on an ACIL task or on a user's env
  behind :class:`acgym.wrappers.ActionConstraintWrapper`; ``run`` returns a
  :class:`DTWILResult` (``to_dataset``, ``save``);
* :class:`DTWILConfig`, :class:`ModelConfig`, the profiles and per-env presets
  (:mod:`surrogate.config`);
* :mod:`surrogate.models` (dynamics ensemble, fall risk), :mod:`surrogate.planning` (CEM,
  alignment objective and controller), :mod:`surrogate.checkpoint`, :mod:`surrogate.export`.

Names are imported on first use, so ``import surrogate`` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "DTWIL": "surrogate.dtwil",
    "DTWILResult": "surrogate.dtwil",
    "generate_surrogates": "surrogate.dtwil",
    "load_result": "surrogate.dtwil",
    "DTWILConfig": "surrogate.config",
    "ModelConfig": "surrogate.config",
    "ConfigError": "surrogate.config",
    "PROFILES": "surrogate.config",
    "ENV_PRESETS": "surrogate.config",
    "register_env_preset": "surrogate.config",
    "make_config": "surrogate.config",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'surrogate' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
