"""The one registry of learners: method name -> (module, class, default constructor settings).

The comparison runner and the ``acil`` command line look learners up here (``baselines.LEARNERS``
is this mapping, name -> :class:`LearnerEntry`) and build a learner as
``entry.cls(env, demonstrations, seed=seed, **entry.defaults, **settings)``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any

from acgym.errors import ACILError


@dataclass(frozen=True)
class LearnerEntry:
    """One registered learner.

    Attributes:
        name: the method name used by the runner and the CLI (``"cfil_sa"``).
        module: the module that defines the class (``"baselines.cfil"``).
        class_name: the class (``"CFIL"``).
        defaults: constructor settings that make this method out of the class
            (``{"inputs": "sa"}``).
        display: the name in tables (``"CFIL-sa"``).
        online: whether it interacts with the env (BC does not).
    """

    name: str
    module: str
    class_name: str
    defaults: dict[str, Any] = field(default_factory=dict)
    display: str = ""
    online: bool = True

    @property
    def cls(self) -> type:
        """The learner class (imported on first use)."""
        return getattr(importlib.import_module(self.module), self.class_name)

    @property
    def settings(self) -> tuple[str, ...]:
        """The keyword settings the learner takes (besides ``env`` and ``demonstrations``)."""
        from baselines.settings import known_settings

        return tuple(k for k in known_settings(self.cls) if k not in ("env", "demonstrations"))

    def check_settings(self, settings: dict[str, Any]) -> None:
        """Raise :class:`~baselines.settings.UnknownSettingError` for a key of ``settings``
        this learner does not take (the values are checked when the learner is built)."""
        from baselines.settings import check_known

        check_known(self.name, settings, self.settings)


_ENTRIES = (
    LearnerEntry("bc", "baselines.bc", "BC", {}, "BC", online=False),
    LearnerEntry("bco", "baselines.bco", "BCO", {}, "BCO"),
    LearnerEntry("gail", "baselines.adversarial", "GAIL", {}, "GAIL"),
    LearnerEntry("gaifo", "baselines.adversarial", "GAIfO", {}, "GAIfO"),
    LearnerEntry("airl", "baselines.adversarial", "AIRL", {}, "AIRL"),
    LearnerEntry("sail", "baselines.sail", "SAIL", {}, "SAIL"),
    LearnerEntry("opolo", "baselines.opolo", "OPOLO", {}, "OPOLO"),
    LearnerEntry("cfil_s", "baselines.cfil", "CFIL", {"inputs": "s"}, "CFIL-s"),
    LearnerEntry("cfil_sa", "baselines.cfil", "CFIL", {"inputs": "sa"}, "CFIL-sa"),
    LearnerEntry("difo", "baselines.difo", "DIFO", {}, "DIFO"),
)

#: method name -> :class:`LearnerEntry`, in the paper's table order.
LEARNERS: dict[str, LearnerEntry] = {e.name: e for e in _ENTRIES}


def get_learner(name: str) -> LearnerEntry:
    """The registered learner ``name``.

    Raises:
        ACILError: an unknown name (the message lists the known ones).
    """
    try:
        return LEARNERS[name]
    except KeyError:
        raise ACILError(f"unknown learner {name!r}; choose from {', '.join(LEARNERS)}") from None
