"""A run's learned policies, from the checkpoints its learners left, outside the graph (core: no rclpy).

    from bci_learning.trained import load_policy
    env, policy = load_policy("runs/<id>", "rl")    # or "hf": pi_HF from F-hat
    action = int(policy.greedy(obs[None])[0])       # greedy, as the evaluator node runs it
    env.evaluate(policy.greedy)                     # SPL over the start set

The env is the one the run's sim stepped (its task and robot, from config.yaml). A checkpoint
loads with weights_only=True, and its weights pass the layout check a Weights message does, so
one of another network size is refused naming the tensor.
"""
import pathlib

from bci_sim.tasks import run_env
import pybullet

from .nets import load_checkpoint
from .policies import HFPolicy, RLPolicy
from .run_summary import saved_config
from .weights import WeightsLayoutError, flat, message_fields

CHECKPOINTS = {"hf": "hf_checkpoint.pt", "rl": "rl_checkpoint.pt"}
LEARNERS = {"hf": "hf_learner", "rl": "ppo_learner"}


def load_policy(run_dir, policy_id: str) -> tuple:
    """(env, policy) of `policy_id` ("hf" or "rl") from run_dir's checkpoint, at the version it holds;
    ValueError naming what is missing when the run has no such policy."""
    run_dir = pathlib.Path(run_dir)
    config = saved_config(run_dir)
    if "sim" not in config:
        raise ValueError(f"{run_dir}: no config.yaml of launch.py's, so no task to run a policy in")
    path = run_dir / CHECKPOINTS[policy_id]
    if not path.is_file():
        raise ValueError(f"{run_dir}: no {path.name}; its {LEARNERS[policy_id]} did not run, or stopped before "
                         "its first checkpoint")
    checkpoint = load_checkpoint(path, "net", "version")
    try:
        env = run_env(config["sim"])
    except (OSError, pybullet.error) as err:  # a run from another machine, whose robot's URDF is not here
        raise ValueError(f"{run_dir}: its {config['sim']['task']} task cannot be built here: {err}") from None
    learner = config[LEARNERS[policy_id]]  # the network's size (and pi_HF's behaviour temperature)
    obs_dim, n_actions = len(env.observation_bounds()[0]), env.action_space.n
    policy = HFPolicy(obs_dim, n_actions, learner["hidden"], learner["temperature"]) if policy_id == "hf" \
        else RLPolicy(obs_dim, n_actions, learner["hidden"])
    params = {name: tensor.numpy() for name, tensor in checkpoint["net"].items()}
    try:
        policy.load(checkpoint["version"], *message_fields(flat(params)))
    except WeightsLayoutError as err:
        raise WeightsLayoutError(f"{path} does not fit the network of its run's config.yaml: {err}") from None
    return env, policy
