"""Learner settings: their errors and the checks every constructor runs before any work.

* :class:`SettingsError` (an :class:`~acgym.errors.ACILError` and a ``ValueError``): a setting
  out of its range, naming the learner, the field, the allowed range and the value given;
  :class:`UnknownSettingError` (also a ``TypeError``): a keyword the learner does not take,
  with the known ones (and the closest match).
* :func:`at_least`, :func:`positive`, :func:`non_negative`, :func:`one_of`: the range checks.
* :func:`known_settings`: the keywords a learner class takes (its ``__init__`` and its bases').
* :func:`check_known`: unknown keys of a settings dict -> :class:`UnknownSettingError`.
* :func:`check_expert_actions`: which demo actions an action-reading discriminator compares.
* :func:`check_sb3_kwargs`: ``gen_kwargs`` / ``policy_kwargs`` checked against the SB3 algorithm
  and policy classes they go to, so a typo fails here and not as a ``TypeError`` inside SB3.

Example:
    >>> from baselines.settings import at_least
    >>> at_least("BC", 1, batch_size=0)
    Traceback (most recent call last):
    ...
    baselines.settings.SettingsError: BC: batch_size must be an integer >= 1, got 0
"""

from __future__ import annotations

import difflib
import inspect
import math
import numbers
from collections.abc import Iterable, Mapping
from typing import Any

from acgym.errors import ACILError


class SettingsError(ACILError, ValueError):
    """A learner setting out of its allowed range (the message names the field and the range).
    """


class UnknownSettingError(SettingsError, TypeError):
    """A keyword a learner (or the SB3 class behind it) does not take."""


def _is_integer(value: Any) -> bool:
    if isinstance(value, bool):
        return False
    if isinstance(value, numbers.Integral):
        return True
    return isinstance(value, float) and value.is_integer()


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(
        float(value))


def at_least(owner: str, minimum: int, **values: Any) -> None:
    """Each value an integer ``>= minimum``, else :class:`SettingsError`.

    Example: ``at_least("BCO", 1, idm_batches=idm_batches, bc_epochs=bc_epochs)``.
    """
    for name, value in values.items():
        if not _is_integer(value) or int(value) < minimum:
            raise SettingsError(f"{owner}: {name} must be an integer >= {minimum}, got "
                                f"{value!r}")


def positive(owner: str, **values: Any) -> None:
    """Each value a finite number ``> 0``, else :class:`SettingsError`."""
    for name, value in values.items():
        if not _is_number(value) or not float(value) > 0:
            raise SettingsError(f"{owner}: {name} must be a finite number > 0, got {value!r}")


def non_negative(owner: str, **values: Any) -> None:
    """Each value a finite number ``>= 0``, else :class:`SettingsError`."""
    for name, value in values.items():
        if not _is_number(value) or float(value) < 0:
            raise SettingsError(f"{owner}: {name} must be a finite number >= 0, got {value!r}")


#: What an action-reading discriminator compares the learner's applied actions with
#: (:func:`check_expert_actions`).
EXPERT_ACTIONS = ("raw", "projected")


def check_expert_actions(owner: str, value: str, reads_actions: bool) -> None:
    """Check a learner's ``expert_actions`` setting: ``"raw"`` (the default, the paper's), the
    demos' actions as recorded, often infeasible for the constrained robot and so separable
    from any applied action for that reason alone; or ``"projected"``, each demo action
    projected onto the env's constraint at its own state. Only a learner whose discriminator
    reads actions (``reads_actions``) may ask for ``"projected"``.

    Raises:
        SettingsError: an unknown value, or ``"projected"`` for a learner that reads none.
    """
    one_of(owner, "expert_actions", value, EXPERT_ACTIONS,
           "raw: as recorded; projected: projected at their states by the env's constraint")
    if value != "raw" and not reads_actions:
        raise SettingsError(f"{owner}: expert_actions={value!r} changes nothing: {owner} reads "
                            "no expert actions; leave it 'raw'")


def one_of(owner: str, name: str, value: Any, choices: Iterable[Any], hint: str = "") -> None:
    """``value`` among ``choices``, else :class:`SettingsError` listing them."""
    choices = tuple(choices)
    if value not in choices:
        extra = f" ({hint})" if hint else ""
        raise SettingsError(f"{owner}: {name} must be one of {choices}{extra}, got {value!r}")


def known_settings(cls: type) -> tuple[str, ...]:
    """The keyword names ``cls(...)`` takes: the named parameters of ``__init__`` of ``cls`` and
    of every base class whose ``__init__`` it reaches through ``**kwargs``, in order."""
    names: list[str] = []
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None or klass is object:
            continue
        params = inspect.signature(inspect.unwrap(init)).parameters.values()
        for p in params:
            if p.name != "self" and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) \
                    and p.name not in names:
                names.append(p.name)
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            break
    return tuple(names)


def check_known(owner: str, given: Iterable[str], known: Iterable[str], what: str = "setting"
                ) -> None:
    """Raise :class:`UnknownSettingError` for the first keys of ``given`` not in ``known``.

    Args:
        owner: who takes them (``"GAIL"``, ``"GAIL gen_kwargs (PPO)"``).
        given: the keys given.
        known: the keys allowed.
        what: what a key is called in the message.
    """
    known = list(known)
    unknown = [k for k in given if k not in known]
    if unknown:
        close = difflib.get_close_matches(unknown[0], known, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise UnknownSettingError(f"{owner}: unknown {what}(s) {unknown}{hint} Known: "
                                  f"{sorted(known)}")


def _init_params(cls: type, skip: Iterable[str]) -> list[str]:
    skip = set(skip)
    names: list[str] = []
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None or klass is object:
            continue
        params = inspect.signature(init).parameters.values()
        names += [p.name for p in params if p.name not in skip and p.name not in names
                  and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            break
    return names


#: Integer settings of SB3 algorithms and their smallest allowed values.
_SB3_MINIMUM = {"n_steps": 1, "batch_size": 1, "n_epochs": 1, "buffer_size": 1,
                "learning_starts": 0, "gradient_steps": -1, "policy_delay": 1, "n_envs": 1}


def check_sb3_kwargs(owner: str, algo_class: type, gen_kwargs: Mapping[str, Any] | None,
                     policy_kwargs: Mapping[str, Any] | None, managed: Iterable[str] = ()
                     ) -> None:
    """Check the keyword dicts a learner passes to an SB3 algorithm and its ``MlpPolicy``.

    Args:
        owner: the learner's name, for the messages.
        algo_class: the SB3 algorithm class (``PPO``, ``SAC``, a subclass).
        gen_kwargs: its keyword arguments.
        policy_kwargs: the policy's keyword arguments.
        managed: algorithm keywords the learner sets itself (not allowed in ``gen_kwargs``).

    Raises:
        UnknownSettingError: a key neither class takes, or one the learner manages.
        SettingsError: an integer setting below its minimum (``n_steps``, ``batch_size``, ...).
    """
    fixed = {"self", "policy", "env", "seed", "device", "verbose", "policy_kwargs",
             "_init_setup_model", *managed}
    gen_kwargs = dict(gen_kwargs or {})
    taken = [k for k in gen_kwargs if k in fixed]
    if taken:
        raise UnknownSettingError(f"{owner}: gen_kwargs may not set {taken}; the learner sets "
                                  "them (use its own settings: seed, device, policy_kwargs)")
    check_known(f"{owner} gen_kwargs ({algo_class.__name__})", gen_kwargs,
                _init_params(algo_class, fixed), "keyword")
    for key, minimum in _SB3_MINIMUM.items():
        if key in gen_kwargs and isinstance(gen_kwargs[key], numbers.Number):
            at_least(f"{owner} gen_kwargs", minimum, **{key: gen_kwargs[key]})
    if policy_kwargs:
        aliases = getattr(algo_class, "policy_aliases", {})
        policy_class = aliases.get("MlpPolicy")
        if policy_class is not None:
            check_known(f"{owner} policy_kwargs ({policy_class.__name__})", policy_kwargs,
                        _init_params(policy_class, ("self", "observation_space",
                                                    "action_space", "lr_schedule")),
                        "keyword")
