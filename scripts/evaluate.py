#!/usr/bin/env python3
"""Run a finished run's learned policies again, greedy, from its checkpoints.

    python scripts/evaluate.py runs/<id>                      # pi_HF and pi_RL: SPL over the start set
    python scripts/evaluate.py runs/<id> --policy rl --gui    # watch pi_RL in a pybullet window
    python scripts/evaluate.py runs/<id> --gif rl.gif         # ... or in an animated GIF (no display needed)
    python scripts/evaluate.py runs/<id> --json

Each policy is the last version its learner checkpointed (hf_checkpoint.pt, rl_checkpoint.pt),
run in the task and with the robot of the run's sim, from every start state as the evaluator
node runs it; where the run's evaluator judged the same version, its SPL is printed beside.
--gui and --gif show the greedy episodes from --episodes start states spread over the start set.
In Python: bci_learning.trained.load_policy (its docstring).
"""
import argparse
import json
import pathlib
import sys
import time

from workspace import HelpFormatter, finite_float, output_folder, reenter

reenter(__file__)

NAMES = {"hf": "pi_HF", "rl": "pi_RL"}


def greedy_episode(env, policy, start_state: int, episode: int) -> tuple:
    """The states of one greedy episode from start_state, and how it ended (env.step's info)."""
    obs, info = env.reset(options={"start_state": start_state, "episode": episode})
    states = [info["state_id"]]
    while True:
        obs, _, terminated, truncated, info = env.step(int(policy.greedy(obs[None])[0]))
        states.append(info["state_id"])
        if terminated or truncated:
            return states, info


def show(env, policy, n_episodes: int, pace_s: float, gui: bool, gif: str) -> list:
    """Play n_episodes greedy episodes in the task's pybullet scene: in a window (gui) or as the
    frames of an animated GIF; one line per episode."""
    import numpy as np
    from bci_sim.table_env import OUTCOME_NAMES
    scene = env.scene(gui=gui)
    starts = env.starts[np.linspace(0, len(env.starts) - 1, min(n_episodes, len(env.starts))).round().astype(int)]
    frames, lines = [], []
    for episode, start in enumerate(starts):
        states, info = greedy_episode(env, policy, int(start), episode)
        for state in states:
            scene.set_joints(env.joint_angles(state))
            if gif:
                frames.append(scene.render(320, 240))
            if gui:
                time.sleep(pace_s)
        lines.append(f"  episode {episode} from state {start}: {OUTCOME_NAMES[info['outcome']]} after "
                     f"{info['step']} steps (shortest {info['optimal_steps']}), SPL {info['spl']:.3f}")
    scene.close()
    if gif:
        from PIL import Image
        images = [Image.fromarray(f) for f in frames]
        images[0].save(gif, save_all=True, append_images=images[1:], duration=round(pace_s * 1000), loop=0)
    return lines


def logged_figures(run_dir: pathlib.Path) -> dict:
    """{(policy_id, version): Evaluation} of the run's evaluator, from its log ({} without one)."""
    from bci_learning.run_summary import load_run
    if not (run_dir / "run.mcap").is_file():
        return {}
    return {(e.policy_id, e.version): e for _, e in load_run(run_dir, topics=("eval",)).topics.get("eval", [])}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("run", help="a run directory of launch.py's")
    p.add_argument("--policy", choices=("hf", "rl", "both"), default="both",
                   help="which policy: pi_HF (hf), pi_RL (rl), or each the run checkpointed")
    p.add_argument("--gui", action="store_true", help="play the greedy episodes in a pybullet window (needs a display)")
    p.add_argument("--gif", metavar="PATH", help="write the greedy episodes as an animated GIF (320 x 240)")
    p.add_argument("--episodes", type=int, default=5, help="--gui, --gif: how many start states to play from")
    p.add_argument("--pace", type=finite_float, default=0.1, help="--gui, --gif: seconds each step is shown")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = p.parse_args(argv)
    from bci_sim.scene import display_error
    if args.gui and (why := display_error()):
        p.error(f"--gui {why}")
    if args.episodes < 1 or args.pace < 0:
        p.error(f"--episodes {args.episodes} must be >= 1 and --pace {args.pace:g} >= 0")
    if args.gif and args.policy == "both":
        p.error("--gif: one policy at a time (--policy hf or rl)")
    if args.gif and pathlib.Path(args.gif).suffix.lower() != ".gif":
        p.error(f"--gif {args.gif}: a .gif file")
    if args.gif:
        output_folder(p, "--gif", pathlib.Path(args.gif).parent)  # before the episodes are played, not after

    from bci_learning.run_summary import saved_config
    from bci_learning.trained import CHECKPOINTS, load_policy
    run_dir = pathlib.Path(args.run)
    if not run_dir.is_dir():
        p.error(f"{run_dir}: no such run directory")
    wanted = [args.policy] if args.policy != "both" else [k for k, name in CHECKPOINTS.items()
                                                          if (run_dir / name).is_file()]
    if not wanted:
        p.error(f"{run_dir}: no checkpoint of either learner ({', '.join(CHECKPOINTS.values())})")
    logged = logged_figures(run_dir)
    figures, lines = {}, []
    for policy_id in wanted:
        try:
            env, policy = load_policy(run_dir, policy_id)
        except ValueError as err:
            p.error(str(err))
        result = env.evaluate(policy.greedy)
        seen = logged.get((policy_id, policy.version))
        figures[policy_id] = {"version": policy.version, **result, "logged_spl": seen.spl if seen else None,
                              "steps": seen.steps if seen and policy_id == "rl" else None}
        behind = "labels" if policy_id == "hf" else "PPO updates"
        judged = f"the run's evaluator: SPL {seen.spl:.3f}" if seen else \
            "the run's evaluator did not judge this version (--eval-every, --eval-every-rl)"
        lines.append(f"  {NAMES[policy_id]} after {policy.version} {behind}: SPL {result['spl']:.3f}, "
                     f"{result['goals']} goals, {result['collisions']} collisions, {result['timeouts']} time-outs; "
                     f"{judged}")
        if args.gui or args.gif:
            lines += show(env, policy, args.episodes, args.pace, args.gui, args.gif)
    sim = saved_config(run_dir)["sim"]
    if args.json:
        print(json.dumps({"run": str(run_dir), "task": sim["task"], "urdf": sim.get("urdf", ""),
                          "policies": figures}, indent=2))
    else:
        print(f"{run_dir}: {sim['task']} with {sim.get('urdf') or 'its own robot'}, greedy from each of the "
              f"{result['n_starts']} start states")
        print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
