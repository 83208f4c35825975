"""One place that turns a task name and its parameters into an environment."""
from .reaching import ReachingConfig, ReachingEnv

TASKS = ("reaching",)


def make_env(task: str, seed: int = 0, backend: str = "table", **params):
    if task == "reaching":
        return ReachingEnv(ReachingConfig.from_dict(params), backend=backend, seed=seed)
    raise ValueError(f"unknown task {task!r}; known: {', '.join(TASKS)}")
