"""One place that turns a task name and its parameters into an environment."""
from .navigation import NavigationConfig, NavigationEnv
from .reaching import ReachingConfig, ReachingEnv

CONFIGS = {"reaching": ReachingConfig, "navigation": NavigationConfig}
TASKS = tuple(CONFIGS)


def task_config(task: str):
    if task not in CONFIGS:
        raise ValueError(f"unknown task {task!r}; known: {', '.join(TASKS)}")
    return CONFIGS[task]


def make_env(task: str, seed: int = 0, backend: str = "table", **params):
    """params: fields of the task's config; an empty urdf means the task's own robot."""
    config = task_config(task).from_dict({k: v for k, v in params.items() if not (k == "urdf" and not v)})
    if task == "reaching":
        return ReachingEnv(config, backend=backend, seed=seed)
    if backend != "table":
        raise ValueError(f"the {task} task has the table backend only (its table is built by pybullet)")
    return NavigationEnv(config, seed=seed)


def run_env(sim: dict, **params):
    """The env a run's sim stepped, from its config's `sim` section: the robot decides which
    cells the arm reaches and the shortest paths, so a table built for another is not the run's."""
    return make_env(sim["task"], urdf=sim.get("urdf", ""), **params)
