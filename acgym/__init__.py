"""acgym: action-constrained Gymnasium tasks for imitation learning.

``import acgym`` registers the eight constrained tasks (``ACIL/Maze2d-MB-v0`` ...) and their
unconstrained bases (``ACIL/Hopper-v0`` ...) with Gymnasium.
"""

from acgym.tasks import BASE_ENVS, TASKS, get_task, make_constrained_env, register_tasks

__version__ = "0.1.0"

register_tasks()

__all__ = ["TASKS", "BASE_ENVS", "get_task", "make_constrained_env", "__version__"]
