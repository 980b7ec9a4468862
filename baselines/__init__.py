"""baselines: SB3-compatible imitation learners for the ACIL comparison (``docs/baselines.md``).

* :class:`~baselines.bc.BC`: behavioural cloning into an SB3 ``ActorCriticPolicy``;
* :class:`~baselines.adversarial.GAIL` (``D(s, a)``), :class:`~baselines.adversarial.GAIfO`
  (``D(s, s')``), :class:`~baselines.adversarial.AIRL` (``f = g + gamma h(s') - h(s)``,
  logit ``f - log pi``) on the shared :class:`~baselines.adversarial.AdversarialTrainer`
  (SB3 generator, PPO by default or SAC);
* :class:`~baselines.bco.BCO`: BCO(alpha), an inverse dynamics model fit on the learner's own
  projected interaction, then BC on the inferred actions, iterated;
* :class:`~baselines.sail.SAIL` (PPO), :class:`~baselines.opolo.OPOLO` (TD3),
  :class:`~baselines.cfil.CFIL` (SAC; CFIL-s / CFIL-sa) and :class:`~baselines.difo.DIFO` (SAC):
  the learning-from-observation baselines of ``docs/baselines_lfo.md``;
* :func:`~baselines.evaluation.evaluate_policy`: return / success rate, ``d_dtw`` and projection
  rate in the constrained (projecting) env;
* :data:`LEARNERS` (:mod:`baselines.registry`): method name -> learner, the one registry the
  comparison runner and the command line use.

Every learner has Stable-Baselines3's shape (:mod:`baselines.learner`):
``Learner(env, demonstrations, seed=0, **settings)``, ``learn(total_timesteps, callback=None)``,
``predict(obs, deterministic=True)``, ``save(path)`` / ``Learner.load(path, env=None)`` of the
whole learner (a loaded learner continues exactly where the saved one stopped). ``env`` is an
ACIL task, any Gymnasium id or an env instance, with ``constraint=`` to wrap it in
``acgym``'s ``ActionConstraintWrapper``; every executed action is feasible. Periodic evaluation
with the best checkpoint kept is an SB3 callback (:class:`~baselines.callbacks.EvalCallback`);
bad settings raise :class:`~baselines.settings.SettingsError`. Names are imported lazily, so
``import baselines`` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "BC": "baselines.bc",
    "BCO": "baselines.bco",
    "SAIL": "baselines.sail",
    "OPOLO": "baselines.opolo",
    "CFIL": "baselines.cfil",
    "DIFO": "baselines.difo",
    "GAIL": "baselines.adversarial",
    "GAIfO": "baselines.adversarial",
    "AIRL": "baselines.adversarial",
    "AdversarialTrainer": "baselines.adversarial",
    "Learner": "baselines.learner",
    "EvalCallback": "baselines.callbacks",
    "EnvSource": "baselines.envs",
    "SettingsError": "baselines.settings",
    "UnknownSettingError": "baselines.settings",
    "EvalResult": "baselines.evaluation",
    "evaluate_policy": "baselines.evaluation",
    "LEARNERS": "baselines.registry",
    "get_learner": "baselines.registry",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'baselines' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
