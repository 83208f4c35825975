#!/usr/bin/env python3
"""Start the Active Brain-Guided RL graph: every node its own process, one run directory.

    python scripts/launch.py --task reaching --feedback oracle --accuracy 0.7 --labels 300

Each run gets runs/<id>/ (run.mcap + metadata.yaml, config.yaml, params.yaml, logs/,
summary.json), its own ROS_DOMAIN_ID and localhost-only discovery unless told otherwise.
The launcher stops the graph when the phase ends (K labels, or the step budget), on Ctrl-C,
or when any node dies (then it names the node, shows its last log lines, exits 1).
"""
import argparse
import faulthandler
import fcntl
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import threading
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
from domain_lease import DomainLease  # noqa: E402
from workspace import HelpFormatter, finite_float, given, reenter  # noqa: E402

reenter(__file__)

import yaml  # noqa: E402

NAMESPACE = "/bci"
HF_NODES = (  # (name, package, executable) in NAMESPACE
    ("sim", "bci_sim", "sim"),
    ("actor", "bci_learning", "actor"),
    ("arbiter", "bci_learning", "arbiter"),
    ("hf_learner", "bci_learning", "hf_learner"),
)
FEEDBACK_NODES = {  # what answers the arbiter's queries on feedback_raw: swapped with --feedback
    "oracle": (("oracle", "bci_eeg", "oracle"),),
    "eeg": (("eeg_source", "bci_eeg", "eeg_source"), ("eeg_decoder", "bci_eeg", "eeg_decoder")),
    # --calibrate: the EEG is recorded beside the ground truth, nothing is decoded
    "calibration": (("eeg_source", "bci_eeg", "eeg_source"), ("oracle", "bci_eeg", "oracle")),
}
# an RL actor's own topics stay in its namespace; these are shared by the whole graph
SHARED_TOPICS = ("phase", "rollout", "hf/weights", "rl/weights", "rl/stats")
# the learners publish their first weights at start, and their stats beside them: the actors act
# on nothing else, so a phase starts once the stats of every learner of the run have arrived
LEARNER_STATS = {"hf_learner": "hf", "ppo_learner": "rl"}
UNHEARD_HINT_S = 10.0  # with --only: a part that has heard none of the nodes it needs elsewhere by then says so
# --calibrate: EEG recorded before the first action and after the last, so that export_calibration.py keeps them
# (recordings.recording_from_log): the band-pass's settling (1 s) and the baseline (0.2 s) before an onset; its
# epoch (0.8 s), the settling again and the BDF's last whole second after it
CALIBRATION_LEAD_S, CALIBRATION_TAIL_S = 1.5, 3.0


def node_specs(config: dict) -> list:
    """Every process of the run as (key, namespace, name, package, executable); the recorder
    starts first and stops last. RL actor k is a sim + rl_actor pair in NAMESPACE/actor_k."""
    specs = [("recorder", NAMESPACE, "recorder", "bci_learning", "recorder")]
    if config["run"]["hf_phase"]:
        nodes = HF_NODES + FEEDBACK_NODES[config["run"]["feedback"]]
        specs += [(name, NAMESPACE, name, pkg, exe) for name, pkg, exe in nodes]
        if "camera" in config:  # --camera-rate: renders the HF phase's sim from its joint_states
            specs.append(("camera", NAMESPACE, "camera", "bci_sim", "camera"))
    elif config["run"].get("serve_hf"):  # resumed: F-hat's weights for the guided steps that are left
        specs.append(("hf_learner", NAMESPACE, "hf_learner", "bci_learning", "hf_learner"))
    specs.append(("evaluator", NAMESPACE, "evaluator", "bci_learning", "evaluator"))
    if config["run"]["rl_steps"]:
        specs.append(("ppo_learner", NAMESPACE, "ppo_learner", "bci_learning", "ppo_learner"))
        for k in range(config["run"]["actors"]):
            ns = f"{NAMESPACE}/actor_{k}"
            specs += [(f"actor_{k}.sim", ns, "sim", "bci_sim", "sim"),
                      (f"actor_{k}.actor", ns, "actor", "bci_learning", "rl_actor")]
    return specs


class ClosedPipeTolerant:
    """sys.stdout or sys.stderr that, once its reader has gone (`launch.py | head`, a pager quit),
    sends the rest to /dev/null: a print to the closed pipe would raise BrokenPipeError and end
    the launcher mid-run, its nodes with it and the run without its log's summary."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, text: str) -> int:
        try:
            return self.stream.write(text)
        except BrokenPipeError:
            self.to_devnull()
            return len(text)

    def flush(self) -> None:
        try:
            self.stream.flush()
        except BrokenPipeError:
            self.to_devnull()

    def to_devnull(self) -> None:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, self.stream.fileno())
        os.close(devnull)

    def __getattr__(self, name):
        return getattr(self.stream, name)


class ConfigError(ValueError):
    pass


def run_directory(args, default_id: str, out=None) -> tuple:
    """(run id, absolute run directory): --run-id names a folder of --out (or of `out`), it is not a path."""
    run_id = default_id if args.run_id is None else args.run_id
    if run_id in ("", ".", "..") or pathlib.PurePath(run_id).name != run_id:
        raise ConfigError(f"--run-id {run_id!r}: a run directory's name in --out, not a path")
    return run_id, str(pathlib.Path(out or args.out, run_id).resolve())


def hold_run(run_dir: pathlib.Path) -> None:
    """A shared lock on the run's config.yaml until this launcher ends: its descriptor is never
    closed, and the kernel drops the lock with the process, killed or not. It is what tells
    --resume that the run is still going, or being resumed (the nodes do not inherit it)."""
    fcntl.flock(os.open(run_dir / "config.yaml", os.O_RDONLY), fcntl.LOCK_SH)


def still_running(run_dir: pathlib.Path) -> bool:
    """Whether a launcher holds the run (hold_run)."""
    with open(run_dir / "config.yaml") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
    return False


def parse_args(argv):
    from bci_eeg.lsl import TIMEOUT_S
    from bci_eeg.electrodes import INTERPOLATE_BADS
    from bci_learning.gating import GateConfig
    from bci_learning.hf_config import HFConfig
    from bci_learning.ppo_config import PPOConfig
    from bci_learning.rollouts import FlowControl
    from bci_sim.table_env import REWARDS
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("--task", default="reaching", help="task to learn: reaching (the 3D arm) or navigation (the 2D robot)")
    p.add_argument("--feedback", default="oracle", choices=["oracle", "eeg"], help="feedback source")
    p.add_argument("--accuracy", type=finite_float, default=0.7, help="simulated oracle accuracy C")
    p.add_argument("--subject", default="S2", help="--feedback eeg: the simulated subject who watches (S1..S6)")
    p.add_argument("--eeg-model", default=None, help="--feedback eeg: decoder from scripts/train_eeg.py "
                                                      "(default: models/<subject>.pt)")
    p.add_argument("--eeg-file", default=None, help="--feedback eeg: replay this BDF/EDF/FIF/XDF recording instead")
    p.add_argument("--eeg-event", action="append", default=[], metavar="LABEL=CODE",
                   help="--eeg-file: correct=CODE or error=CODE, repeated: the recording's own codes of the action "
                        "onsets (a trigger value or an annotation's text), as train_eeg.py --event takes them")
    p.add_argument("--eeg-lsl", default=None, metavar="NAME",
                   help="--feedback eeg: read the live amplifier stream NAME from Lab Streaming Layer instead")
    p.add_argument("--eeg-unit", default="", help="--eeg-lsl: the stream's unit where its metadata gives none "
                                                  "(microvolts, millivolts, volts)")
    p.add_argument("--eeg-lsl-timeout", type=finite_float, default=TIMEOUT_S, metavar="S",
                   help="--eeg-lsl: seconds to wait for the stream before the run stops naming it")
    p.add_argument("--interpolate-bads", type=finite_float, default=INTERPOLATE_BADS, metavar="FRACTION",
                   help="--feedback eeg: interpolate flat or saturated channels (an electrode off) from their "
                        "neighbours, up to this fraction of the model's channels; an epoch with more is refused "
                        "and its query times out (0: refuse every epoch with one)")
    p.add_argument("--calibrate", action="store_true",
                   help="record an EEG calibration session instead of learning: the arm acts at random, every "
                        "action shown at --human-pace and recorded with the EEG (the simulated --subject's or "
                        "--eeg-lsl's); scripts/export_calibration.py turns the run into a BDF for train_eeg.py")
    p.add_argument("--labels", type=int, default=300, help="label budget K (0: no limit)")
    p.add_argument("--steps", type=int, default=0, help="step budget (0: no limit)")
    p.add_argument("--rl-steps", type=int, default=PPOConfig.total_steps, help="t_RL of the PPO phase after K labels (0: none)")
    p.add_argument("--actors", type=int, default=1, help="RL actor+sim pairs sending rollouts to the PPO learner")
    p.add_argument("--no-hf", action="store_true", help="no HF phase: the RL sparse / RL rich baselines")
    p.add_argument("--guided-fraction", type=finite_float, default=PPOConfig.guided_fraction,
                   help="share of t_RL that pi_HF acts (Algorithm 1)")
    p.add_argument("--rollout-window", type=int, default=FlowControl.window,
                   help="segments an RL actor may have sent and not yet acknowledged by the learner (0: no limit)")
    p.add_argument("--ack-timeout", type=finite_float, default=FlowControl.ack_timeout_s,
                   help="seconds an RL actor waits for an acknowledgement before it presumes the segment lost")
    p.add_argument("--eval-every-rl", type=int, default=10, help="evaluate greedy pi_RL every this many PPO updates")
    p.add_argument("--eps-aq", type=finite_float, default=GateConfig.eps_aq, help="active query threshold eps_AQ")
    p.add_argument("--no-aq", action="store_true", help="query every step (the 'no AQ' ablation)")
    p.add_argument("--no-revisit-query", action="store_true",
                   help="query only by confidence, also in a state the episode has been in before")
    p.add_argument("--eps-pb", type=finite_float, default=HFConfig.eps_pb, help="purified buffer threshold eps_PB")
    p.add_argument("--no-pb", action="store_true", help="train on B_HF alone (the 'no PB' ablation)")
    p.add_argument("--temperature", type=finite_float, default=HFConfig.temperature,
                   help="pi_HF behaviour softmax temperature")
    p.add_argument("--eval-every", type=int, default=10, help="evaluate greedy pi_HF every this many labels")
    p.add_argument("--human-pace", type=finite_float, default=GateConfig.human_pace_s,
                   help="seconds a queried action takes")
    p.add_argument("--feedback-timeout", type=finite_float, default=GateConfig.feedback_timeout_s,
                   help="seconds to wait for a label after the motion")
    p.add_argument("--onset-timeout", type=finite_float, default=GateConfig.onset_timeout_s,
                   help="seconds to wait for the sim's onset of a queried motion; past them the query goes out "
                        "stamped with the decision")
    p.add_argument("--reward", default="sparse", choices=REWARDS,
                   help="sparse: a step cost and the goal's reward (the paper's RL sparse); rich adds a cost for "
                        "the distance to the goal (RL rich)")
    p.add_argument("--urdf", default="", help="robot URDF (path, or relative to pybullet_data; default: the task's, "
                                            "xarm/xarm6_robot.urdf or husky/husky.urdf)")
    p.add_argument("--gui", action="store_true",
                   help="show the subject the arm in a pybullet window (needs a display; queries are stamped with "
                        "the moment their motion is on screen)")
    p.add_argument("--camera-rate", type=finite_float, default=0.0, metavar="HZ",
                   help="start the camera node: the scene as camera/image/compressed (JPEG) at up to this rate "
                        "(0: off)")
    p.add_argument("--seed", type=int, default=0, help="the run's seed: the same seed and options, the same run")
    p.add_argument("--out", default=str(ROOT / "runs"),
                   help="parent folder of run directories (with --resume: that of the run resumed, unless given)")
    p.add_argument("--run-id", default=None, help="name of the run directory (default: time-task-seed)")
    p.add_argument("--domain-id", type=int, default=None, help="join this ROS domain (default: a free one)")
    p.add_argument("--network", action="store_true", help="discover peers on the subnet, not only localhost")
    p.add_argument("--peers", default="", metavar="HOST[,HOST...]",
                   help="also discover these hosts by unicast (ROS_STATIC_PEERS), for networks without multicast")
    p.add_argument("--only", default="", metavar="PART[,PART...]",
                   help="start part of the graph, to spread one run over machines in one --domain-id: "
                        "'learners' (everything but the RL actors), 'actors' (the --actors RL actor pairs), "
                        "'actor_K' (one pair) or node keys such as ppo_learner")
    p.add_argument("--foxglove", type=int, default=0, metavar="PORT",
                   help="serve the running graph to the Foxglove app on this WebSocket port (0: off)")
    p.add_argument("--timeout", type=finite_float, default=0, help="stop the run after this many seconds (0: never)")
    p.add_argument("--min-free-mb", type=finite_float, default=100.0, metavar="MB",
                   help="stop the run, or refuse to start it, while less than this is free on the disk of its "
                        "run directory: its log and checkpoints then still finish whole (0: never)")
    p.add_argument("--hung-after", type=finite_float, default=20.0, metavar="S",
                   help="a node that has sent no status for S seconds while alive is taken as hung and stops "
                        "the run (each node reports every second; 0: never); with --only, so do the nodes elsewhere "
                        "that this part needs (actors: the recording machine's; it: the actors), all silent")
    p.add_argument("--resume", default=None, metavar="RUN_DIR",
                   help="continue a stopped or crashed run, with its configuration, in a new run directory: "
                        "its HF phase from F-hat's checkpoint and the labels in its MCAP, or its RL phase "
                        "from the learners' checkpoints")
    p.add_argument("--hf-checkpoint-every", type=int, default=50, help="labels between F-hat checkpoints")
    p.add_argument("--rl-checkpoint-every", type=int, default=20, help="PPO updates between RL checkpoints")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    args = p.parse_args(argv)
    args.given = given(p, args)
    return args


# Options that a kind of run does not use. Given anyway, they are refused: an option that is
# silently ignored leaves the user believing in a run they did not get.
HF_OPTIONS = ("feedback", "accuracy", "labels", "steps", "eps_aq", "no_aq", "no_revisit_query", "eps_pb", "no_pb",
              "temperature", "eval_every", "human_pace", "feedback_timeout", "onset_timeout", "gui", "camera_rate",
              "calibrate", "guided_fraction", "hf_checkpoint_every")
RL_OPTIONS = ("actors", "guided_fraction", "rollout_window", "ack_timeout", "eval_every_rl", "rl_checkpoint_every")
EEG_OPTIONS = ("subject", "eeg_model", "eeg_file", "eeg_event", "eeg_lsl", "eeg_unit", "eeg_lsl_timeout",
               "interpolate_bads")
RESUME_OPTIONS = ("resume", "out", "run_id", "domain_id", "network", "peers", "only", "timeout", "min_free_mb",
                  "hung_after", "quiet")  # where and how long a resumed run runs; the rest is its config.yaml


def refuse_unused(args) -> None:
    """Refuse the options given that the run would not use, by the first rule that finds any."""
    rules = (
        (args.resume, "with --resume, which goes on with the run's own configuration (its config.yaml)",
         set(vars(args)) - set(RESUME_OPTIONS)),
        (args.no_hf, "with --no-hf: it has no HF phase", HF_OPTIONS),
        (args.calibrate, "with --calibrate: the uniform policy, every action judged by the ground truth, no RL phase",
         ("accuracy", "eps_aq", "no_aq", "no_revisit_query", "temperature", "eeg_model", "interpolate_bads",
          "rl_steps", *RL_OPTIONS)),
        (args.rl_steps == 0, "with --rl-steps 0: it has no RL phase", RL_OPTIONS),
        (args.no_aq, "with --no-aq: every step is a query", ("eps_aq", "no_revisit_query")),
        (args.no_pb, "with --no-pb: there is no purified buffer", ("eps_pb",)),
        (args.feedback == "oracle" and not args.calibrate, "with --feedback oracle: the labels are simulated",
         EEG_OPTIONS),
        (args.feedback == "eeg", "with --feedback eeg: the labels are decoded from EEG", ("accuracy",)),
        (args.eeg_file is None, "without --eeg-file: they name the onset codes of a recording", ("eeg_event",)),
        (args.eeg_lsl is None, "without --eeg-lsl: they describe an LSL stream", ("eeg_unit", "eeg_lsl_timeout")),
    )
    for applies, why, options in rules:
        if applies and (unused := [name for name in vars(args) if name in args.given and name in options]):
            raise ConfigError(f"{', '.join('--' + name.replace('_', '-') for name in unused)}: not used {why}")


def resolve_config(args) -> dict:
    """The whole run's configuration; every bad value is refused here, before any node starts."""
    from bci_learning.gating import GateConfig
    from bci_learning.hf_config import HFConfig
    from bci_learning.ppo_config import PPOConfig
    from bci_sim.scene import display_error
    from bci_sim.tasks import TASKS, task_config

    if args.task not in TASKS:
        raise ConfigError(f"--task {args.task!r}: known tasks are {', '.join(TASKS)}")
    urdf = args.urdf or task_config(args.task).urdf
    table = {"task": args.task, "urdf": urdf}  # every node that judges states builds the sim's table
    eeg = {}
    if args.feedback == "eeg" or args.calibrate:
        from bci_eeg.subjects import SUBJECTS
        if args.eeg_file is not None and args.eeg_lsl is not None:
            raise ConfigError("--eeg-file and --eeg-lsl: one EEG source at a time")
        if args.eeg_lsl_timeout <= 0:
            raise ConfigError(f"--eeg-lsl-timeout {args.eeg_lsl_timeout:g}: must be > 0")
        if args.calibrate and args.eeg_file is not None:
            raise ConfigError("--calibrate records a subject watching the arm: a simulated --subject or --eeg-lsl, "
                              "not --eeg-file")
        if args.eeg_file is None and args.eeg_lsl is None and args.subject not in SUBJECTS:
            raise ConfigError(f"--subject {args.subject!r}: simulated subjects are {', '.join(sorted(SUBJECTS))}")
        if args.eeg_file is not None and not pathlib.Path(args.eeg_file).is_file():
            raise ConfigError(f"--eeg-file {args.eeg_file}: no such file")
        if args.eeg_event:
            from bci_eeg.events import parse_events
            try:
                parse_events(args.eeg_event)
            except ValueError as err:
                raise ConfigError(f"--eeg-{err}") from None
        mode = "replay" if args.eeg_file else "lsl" if args.eeg_lsl is not None else "simulated"
        eeg = {"eeg_source": {**table, "subject": args.subject, "mode": mode,
                              "file": str(pathlib.Path(args.eeg_file).resolve()) if args.eeg_file else "",
                              "lsl_name": args.eeg_lsl or "", "lsl_unit": args.eeg_unit,
                              "lsl_timeout": args.eeg_lsl_timeout,
                              **({"rl_steps": args.rl_steps} if mode == "replay" else {}),
                              **({"events": list(args.eeg_event)} if args.eeg_event else {})}}
    if args.feedback == "eeg" and not args.calibrate:
        model = pathlib.Path(args.eeg_model or ROOT / "models" / f"{args.subject}.pt").resolve()
        if not model.is_file():
            raise ConfigError(f"--feedback eeg: no decoder at {model}; calibrate one first:\n"
                              f"  python scripts/collect_offline.py --subject {args.subject} --out data/{args.subject}\n"
                              f"  python scripts/train_eeg.py data/{args.subject} --out {model}")
        if not 0.0 <= args.interpolate_bads <= 1.0:
            raise ConfigError(f"--interpolate-bads {args.interpolate_bads:g}: must be in [0, 1] (a fraction of "
                              "the model's channels)")
        eeg["eeg_decoder"] = {"model": str(model), "interpolate_bads": args.interpolate_bads}
    if args.calibrate:  # the paper's calibration: a random policy, every action judged by the ground truth
        args.feedback, args.accuracy, args.no_aq, args.rl_steps = "calibration", 1.0, True, 0
    if not 0.0 <= args.accuracy <= 1.0:
        raise ConfigError(f"--accuracy {args.accuracy}: must be in [0, 1]")
    negative = [f"{flag} {value:g}" for flag, value in (("--labels", args.labels), ("--steps", args.steps),
                ("--rl-steps", args.rl_steps), ("--timeout", args.timeout), ("--hung-after", args.hung_after),
                ("--min-free-mb", args.min_free_mb),
                ("--seed", args.seed)) if value < 0]
    if negative:
        raise ConfigError(f"{', '.join(negative)}: must be >= 0")
    if not args.no_hf and args.labels == 0 and args.steps == 0 and args.timeout == 0:
        raise ConfigError("--labels, --steps and --timeout are all 0: the run would never end")
    if args.no_hf and args.rl_steps <= 0:
        raise ConfigError("--no-hf needs --rl-steps > 0: there would be nothing to run")
    if args.actors < 1:
        raise ConfigError(f"--actors {args.actors}: must be >= 1")
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        raise ConfigError(f"--domain-id {args.domain_id}: must be in 0..232 (Fast DDS refuses higher ones)")
    gate = GateConfig(eps_aq=args.eps_aq, active_query=not args.no_aq, query_revisits=not args.no_revisit_query,
                      human_pace_s=args.human_pace,
                      feedback_timeout_s=args.feedback_timeout, onset_timeout_s=args.onset_timeout,
                      step_budget=args.steps,
                      wait_for_learner=not args.calibrate,  # a random policy has no label to wait for
                      wait_for_onset=True, n_actions=task_config(args.task)().n_actions)
    hf = HFConfig(eps_pb=args.eps_pb, purified_buffer=not args.no_pb, temperature=args.temperature,
                  label_budget=args.labels)
    ppo = PPOConfig(total_steps=max(args.rl_steps, 1), guided_fraction=0.0 if args.no_hf else args.guided_fraction)
    for name, part in (("arbiter", gate), ("hf_learner", hf), ("ppo_learner", ppo)):
        try:
            part.validate()
        except ValueError as err:
            raise ConfigError(f"{name}: {err}") from None
    if not 0 <= args.camera_rate <= 30:
        raise ConfigError(f"--camera-rate {args.camera_rate:g}: must be in 0..30 Hz")
    if args.gui and (why := display_error()):
        raise ConfigError(f"--gui {why}")
    if not 0 <= args.foxglove <= 65535:
        raise ConfigError(f"--foxglove {args.foxglove}: not a port number")
    if args.rollout_window < 0 or args.ack_timeout <= 0:
        raise ConfigError(f"--rollout-window {args.rollout_window} must be >= 0 and --ack-timeout "
                          f"{args.ack_timeout:g} positive")
    if min(args.eval_every, args.eval_every_rl, args.hf_checkpoint_every, args.rl_checkpoint_every) < 1:
        raise ConfigError("--eval-every, --eval-every-rl, --hf-checkpoint-every and --rl-checkpoint-every must be >= 1")
    run_id, run_dir = run_directory(args, f"{time.strftime('%Y%m%d-%H%M%S')}-{args.task}-s{args.seed}")
    common = {"seed": args.seed, **table}
    rl_actor = {**common, "actors": args.actors, "hidden": hf.hidden, "temperature": hf.temperature,
                "guided": not args.no_hf, "total_steps": ppo.total_steps, "guided_fraction": ppo.guided_fraction,
                "rollout_steps": ppo.rollout_steps, "rollout_window": args.rollout_window,
                "ack_timeout_s": args.ack_timeout}
    actors = {}
    for k in range(args.actors if args.rl_steps else 0):
        # seeds as driver.run_rl gives them: actor k's episodes and draws are its own
        actors[f"actor_{k}/sim"] = {**common, "seed": args.seed * 1000 + k, "reward": args.reward, "gui": False,
                                    "phase": "rl", "joint_state_rate": 0.0, "actor_index": k}
        actors[f"actor_{k}/actor"] = {**rl_actor, "actor_index": k}
    return {
        "run": {"id": run_id, "dir": run_dir, "feedback": args.feedback, "hf_phase": not args.no_hf,
                "subject": None if args.feedback == "oracle" else f"lsl:{args.eeg_lsl}" if args.eeg_lsl is not None
                else f"file:{args.eeg_file}" if args.eeg_file else args.subject,  # who gave the EEG
                "rl_steps": args.rl_steps, "actors": args.actors,
                "timeout_s": args.timeout, "network": args.network, "domain_id": args.domain_id,
                "only": args.only},
        "sim": {**common, "reward": args.reward, "gui": args.gui},
        **({"camera": {**table, "camera_rate": args.camera_rate}} if args.camera_rate else {}),
        "actor": {**common, "policy": "uniform" if args.calibrate else "hf", "hidden": hf.hidden,
                  "temperature": hf.temperature},
        "arbiter": {"rl_steps": args.rl_steps, **{k: getattr(gate, k) for k in gate.__dataclass_fields__}},
        "oracle": {**common, "accuracy": args.accuracy},
        **eeg,
        "hf_learner": {**common, "run_dir": run_dir, "rl_steps": args.rl_steps,
                       "checkpoint_every": args.hf_checkpoint_every,
                       **{k: getattr(hf, k) for k in hf.__dataclass_fields__}},
        "evaluator": {**table, "eval_every": args.eval_every, "eval_every_rl": args.eval_every_rl,
                      "hidden": hf.hidden},
        "ppo_learner": {**common, "run_dir": run_dir, "checkpoint_every": args.rl_checkpoint_every,
                        **{k: getattr(ppo, k) for k in ppo.__dataclass_fields__}},
        **actors,
        "recorder": {"run_dir": run_dir, "foxglove_port": args.foxglove, "urdf": urdf,
                     "foxglove_host": "0.0.0.0" if args.network else "127.0.0.1"},
    }


def check_peers(peers: str) -> None:
    """Each --peers host resolved here: Fast DDS stops the launcher's own node with a traceback,
    once the run directory is made, on one it cannot resolve."""
    import socket
    for host in filter(None, peers.split(",")):
        try:
            socket.getaddrinfo(host, None)
        except (socket.gaierror, UnicodeError) as err:
            raise ConfigError(f"--peers {host}: cannot be resolved ({err})") from None


RUN_SECTIONS = ("run", "sim", "actor", "arbiter", "oracle", "hf_learner", "evaluator", "ppo_learner", "recorder")


def build_task_table(sim: dict, given: str = "--urdf") -> None:
    """The task's pybullet table, built (or found cached) once here rather than by every node at
    once; a robot the task cannot be built with is refused before anything starts."""
    import pybullet
    from bci_sim.tasks import run_env
    try:
        run_env(sim).close()
    except (pybullet.error, OSError, ValueError) as err:
        raise ConfigError(f"{given} {sim['urdf']}: the {sim['task']} task cannot be built with it: {err}") from None


def load_decoder(config: dict) -> None:
    """A decoder file its node could not load, or one that does not fit the stream the run's
    EEG source will send (a simulated subject's cap, a replayed file; an LSL stream is known
    only once found), is refused here, before a run directory is made, rather than by
    eeg_decoder once the graph is up."""
    if "eeg_decoder" not in config:
        return
    from bci_eeg.decoder import DecoderMismatch, ErrPDecoder
    model, source = config["eeg_decoder"]["model"], config["eeg_source"]
    try:
        decoder = ErrPDecoder.load(model)
    except (OSError, ValueError) as err:
        raise ConfigError(f"--eeg-model: {err}") from None
    if source["mode"] == "simulated":
        from bci_eeg.simulated_eeg import SimulatedAmplifier
        from bci_eeg.subjects import SUBJECTS
        amp = SimulatedAmplifier(SUBJECTS[source["subject"]])  # what eeg_source streams
        ch_names, sfreq, stream = amp.ch_names, amp.sfreq, f"simulated subject {source['subject']}'s stream"
    elif source["mode"] == "replay":
        from bci_eeg.events import parse_events
        from bci_eeg.recordings import read_recording
        try:
            raw = read_recording(source["file"], events=parse_events(source["events"]) if "events" in source else None)
        except ValueError as err:  # RecordingError: a file the source could not replay
            raise ConfigError(f"--eeg-file: {err}") from None
        ch_names, sfreq, stream = raw.ch_names, raw.info["sfreq"], source["file"]
    else:
        return
    try:
        decoder.stream_picks(ch_names, sfreq)
    except DecoderMismatch as err:
        raise ConfigError(f"--eeg-model {model} does not fit the {stream}: {err}") from None


def disk_low(path: pathlib.Path, min_free_mb: float) -> str:
    """What is left on the disk of path (or of its nearest existing parent) when that is below
    min_free_mb MiB; '' otherwise."""
    existing = next(p for p in (path, *path.parents) if p.exists())
    free = shutil.disk_usage(existing).free / 2 ** 20
    if free >= min_free_mb:
        return ""
    return f"only {free:.1f} MiB free on the disk of {path} (--min-free-mb {min_free_mb:g})"


def load_checkpoint(path: pathlib.Path, key: str) -> dict:
    """A run's checkpoint holding `key`, read as its learner will read it; anything else is refused."""
    from bci_learning.nets import load_checkpoint as load
    try:
        return load(path, key)
    except ValueError as err:
        raise ConfigError(f"--resume: {err}") from None


def resumed_config(args) -> dict:
    """The configuration of the run in --resume, moved to a new run directory. An HF phase that
    did not end goes on: F-hat from its checkpoint plus the labels of the first run's MCAP that
    the checkpoint lacks, queries and episodes numbered on from the first run. A run whose HF
    phase ended starts in the RL phase from its checkpoints (F-hat's for the guided steps left), each
    actor's episodes numbered on from the first run."""
    from bci_learning.run_summary import BadConfigError, last_message, read_topics, saved_config
    old = pathlib.Path(args.resume).resolve()
    if not (old / "config.yaml").is_file():
        raise ConfigError(f"--resume {args.resume}: not a run directory (no config.yaml)")
    if still_running(old):
        raise ConfigError(f"--resume {args.resume}: that run is still going, or another launcher is resuming it "
                          "(it holds the run's config.yaml); stop that first (Ctrl-C there)")
    try:
        config = saved_config(old)
    except BadConfigError as err:
        raise ConfigError(f"--resume: {err}") from None
    missing = [k for k in RUN_SECTIONS if k not in config]
    if missing:  # the recorder's section is written last: a file cut short lacks it first
        raise ConfigError(f"--resume {args.resume}: its config.yaml lacks {', '.join(missing)} (edited, or cut short)")
    if args.only and args.only != config["run"].get("only", ""):
        raise ConfigError(f"--only {args.only}: the run in --resume ran "
                          + (f"--only {config['run']['only']}" if config["run"].get("only") else "whole"))
    hf, rl = old / "hf_checkpoint.pt", old / "rl_checkpoint.pt"
    run_id, run_dir = run_directory(args, f"{config['run']['id']}-resumed-{time.strftime('%H%M%S')}",
                                    out=None if "out" in args.given else old.parent)  # beside it, unless told
    config["run"].update(id=run_id, dir=run_dir, resumed_from=str(old))
    config["hf_learner"].update(run_dir=run_dir, resume=str(hf) if hf.is_file() else "")
    config["ppo_learner"]["run_dir"] = config["recorder"]["run_dir"] = run_dir
    log = old / "run.mcap"
    pairs = [key.removesuffix("/actor") for key in config if key.endswith("/actor")]
    # each sim numbers its episodes on from its own in the first run, so that its start cells and
    # the draws keyed by episode (bci_sim/seeding.py) are not the first run's again
    sims = ("state", *(f"{a}/state" for a in pairs))
    topics = read_topics(old, topics=("feedback", "phase", "query", *sims),
                         convert={t: lambda m: m.episode for t in sims}) if log.is_file() else {}

    def next_episode(topic: str) -> int:
        return max((e for _, e in topics.get(topic, [])), default=-1) + 1

    labels = sum(f.label >= 0 for _, f in topics.get("feedback", []))
    budget = config["hf_learner"]["label_budget"]
    hf_over = any(m.phase > 1 for _, m in topics.get("phase", [])) or (budget and labels >= budget)
    if config["run"]["hf_phase"] and not hf_over:
        queried = [q.query_id for _, q in topics.get("query", [])]
        if hf.is_file():
            queried += load_checkpoint(hf, "query_ids")["query_ids"].tolist()
        config["hf_learner"]["resume_log"] = str(log) if log.is_file() else ""  # its labels, even if none
        config["arbiter"]["first_query_id"] = max(queried, default=-1) + 1
        config["sim"]["first_episode"] = next_episode("state")
        if config.get("eeg_source", {}).get("mode") == "replay":  # the file goes on where the first run's stopped
            chunk = last_message(log, "eeg/raw") if log.is_file() else None
            config["eeg_source"]["first_sample"] = chunk.first_sample + chunk.n_samples if chunk else 0
        return config
    if not config["run"]["rl_steps"]:
        raise ConfigError(f"--resume {args.resume}: its HF phase ended and it had no RL phase: nothing to resume")
    if config["run"]["hf_phase"] and not hf.is_file():
        raise ConfigError(f"--resume {args.resume}: no hf_checkpoint.pt, its HF phase never ended; start it again")
    start = int(load_checkpoint(rl, "steps")["steps"]) if rl.is_file() else 0
    if start >= config["run"]["rl_steps"]:
        raise ConfigError(f"--resume {args.resume}: its RL phase ended ({start} of t_RL = "
                          f"{config['run']['rl_steps']} steps): nothing to resume")
    config["run"].update(hf_phase=False, serve_hf=hf.is_file())
    config["hf_learner"].update(resume_log="", serve_only=True)
    config["ppo_learner"]["resume"] = str(rl) if rl.is_file() else ""
    for a in pairs:
        config[f"{a}/actor"]["start_steps"] = start
        config[f"{a}/sim"]["first_episode"] = next_episode(f"{a}/state")
    return config


def selected(specs: list, only: str) -> list:
    """The specs that --only names (all of them when it is empty)."""
    if not only:
        return specs
    wanted = set(only.split(","))

    def chosen(key):
        pair = key.split(".")[0]
        return (key in wanted or pair in wanted or ("actors" in wanted and pair.startswith("actor_"))
                or ("learners" in wanted and not pair.startswith("actor_")))
    picked = [spec for spec in specs if chosen(spec[0])]
    known = {"learners", "actors"} | {spec[0] for spec in specs} | {spec[0].split(".")[0] for spec in specs}
    if wanted - known or not picked:
        raise ConfigError(f"--only {only}: parts are learners, actors, " + ", ".join(sorted(known - {"learners", "actors"})))
    return picked


def params_yaml(config: dict) -> dict:
    return {f"{ns}/{name}": {"ros__parameters": config[key.replace(".", "/")]}
            for key, ns, name, _, _ in node_specs(config)}


def set_pdeathsig():
    """Children get SIGTERM if the launcher itself dies, so no node outlives its run."""
    import ctypes
    ctypes.CDLL("libc.so.6").prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


class Graph:
    def __init__(self, config: dict, env: dict):
        self.config, self.env = config, env
        self.dir = pathlib.Path(config["run"]["dir"])
        self.logs = self.dir / "logs"
        self.procs = {}

    def start(self, key, namespace, name, package, executable):
        from ament_index_python.packages import get_package_prefix
        exe = pathlib.Path(get_package_prefix(package), "lib", package, executable)
        log = open(self.logs / f"{key}.log", "w")
        cmd = [str(exe), "--ros-args", "-r", f"__ns:={namespace}", "-r", f"__node:={name}",
               "--params-file", str(self.dir / "params.yaml")]
        if namespace != NAMESPACE:
            cmd += [arg for topic in SHARED_TOPICS for arg in ("-r", f"{topic}:={NAMESPACE}/{topic}")]
        self.procs[key] = (subprocess.Popen(cmd, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                             start_new_session=True, preexec_fn=set_pdeathsig), log)

    def dead(self):
        return [n for n, (p, _) in self.procs.items() if p.poll() is not None]

    def stop(self, names, timeout=10.0):
        for n in names:
            p, _ = self.procs[n]
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.time() + timeout
        for n in names:
            p, log = self.procs[n]
            try:
                p.wait(max(0.1, deadline - time.time()))
            except subprocess.TimeoutExpired:
                print(f"[launch] {n} did not stop in {timeout:.0f} s; killing it")
                p.kill()
                p.wait()
            log.close()

    def tail(self, name, lines=15):
        text = (self.logs / f"{name}.log").read_text(errors="replace").splitlines()
        return "\n".join("    " + line for line in text[-lines:])


class Monitor:
    """An rclpy node inside the launcher: the start barrier, progress, the end of the phase."""

    def __init__(self, namespaces):
        import rclpy
        from bci_msgs.msg import Evaluation, LearnerStats, Phase
        from bci_sim.node_utils import LATCHED_QOS, STREAM_QOS
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        self.rclpy, self.Phase = rclpy, Phase
        rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)  # the launcher's own handlers take SIGINT
        self.node = rclpy.create_node("launcher", namespace=NAMESPACE)
        self.phase_pub = self.node.create_publisher(Phase, "phase", LATCHED_QOS)
        self.done_reason, self.rl_started = None, False
        self.stats, self.hf, self.rl, self.eval, self.rl_eval = None, None, None, None, None
        self.node.create_subscription(Phase, "phase", self.on_phase, LATCHED_QOS)
        self.node.create_subscription(LearnerStats, "arbiter/stats", lambda m: setattr(self, "stats", m), LATCHED_QOS)
        self.node.create_subscription(LearnerStats, "hf/stats", lambda m: setattr(self, "hf", m), LATCHED_QOS)
        self.node.create_subscription(LearnerStats, "rl/stats", lambda m: setattr(self, "rl", m), LATCHED_QOS)
        self.node.create_subscription(Evaluation, "eval", self.on_eval, STREAM_QOS)
        self.OK, self.status = DiagnosticStatus.OK, {}  # node path -> its last (level, message)
        self.announced = None  # node path -> the (level, message) last printed, once the run is on
        self.reported = {}  # node path -> time.monotonic() of its last status (suspend does not count)
        for ns in namespaces:
            self.node.create_subscription(DiagnosticArray, f"{ns}/diagnostics", self.on_diagnostics, LATCHED_QOS)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def on_diagnostics(self, msg):
        now = time.monotonic()
        for status in msg.status:
            self.status[status.name] = (status.level, status.message)
            self.reported[status.name] = now

    def status_changes(self) -> list:
        """'node says LEVEL: message' for each node whose status changed since the last call (an
        electrode off, the stream back); the first call takes them as they are, every one OK."""
        from bci_learning.run_summary import LEVELS
        now = dict(self.status)
        before, self.announced = self.announced, now
        if before is None:
            return []
        return [f"{path} says {LEVELS.get(ord(level), level)}: {message}" for path, (level, message) in now.items()
                if before.get(path) != (level, message)]

    def hung(self, paths, limit: float) -> list:
        """The nodes of `paths` whose last status is more than `limit` seconds old."""
        now = time.monotonic()
        return [p for p in paths if now - self.reported.get(p, now) > limit]

    def all_silent(self, paths, limit: float) -> list:
        """The nodes of `paths` heard from, when there are any and every one of them has sent no
        status for `limit` seconds: started by another launcher, their machine is gone or cut off."""
        now = time.monotonic()
        heard = [p for p in paths if p in self.reported]
        return heard if heard and all(now - self.reported[p] > limit for p in heard) else []

    def heard_any(self, paths) -> bool:
        return any(p in self.reported for p in paths)

    def excuse_silence(self):
        """The launcher itself was stopped (Ctrl-Z) or starved: the gap in what it heard is its own."""
        now = time.monotonic()
        for p in list(self.reported):
            self.reported[p] = now

    def not_ready(self, paths) -> list:
        """'node: why' for each node of `paths` that has not reported, or not reported OK."""
        waiting = {p: self.status.get(p, (None, "no status yet")) for p in paths}
        return [f"{p}: {message}" for p, (level, message) in waiting.items() if level != self.OK]

    def on_eval(self, msg):
        setattr(self, "eval" if msg.policy_id == "hf" else "rl_eval", msg)

    def final_stats_seen(self) -> bool:
        """The PPO learner's last stats (done) reached us: they reach the recorder beside us too."""
        return not self.rl_started or (self.rl is not None and self.rl.done)

    def on_phase(self, msg):
        if msg.phase == self.Phase.PHASE_DONE:
            self.done_reason = msg.reason or "done"
        elif msg.phase == self.Phase.PHASE_RL and not self.rl_started:
            self.rl_started = True
            print(f"[launch] phase RL started ({msg.reason})", flush=True)

    def graph_ready(self, paths, recorder: bool = True, learners=()) -> bool:
        """Every node is up and says OK, every learner in `learners` ("hf", "rl") has published its
        first stats and weights, and (when it is ours) the recorder listens on every topic that has
        a publisher."""
        present = {f"{ns}/{n}" for n, ns in self.node.get_node_names_and_namespaces()}
        if not set(paths) <= present or any(getattr(self, learner) is None for learner in learners):
            return False
        if self.not_ready(paths):
            return False
        if not recorder:
            return True
        for topic, _ in self.node.get_topic_names_and_types():
            if not topic.startswith(NAMESPACE + "/") or not self.node.get_publishers_info_by_topic(topic):
                continue
            if not any(s.node_name == "recorder" for s in self.node.get_subscriptions_info_by_topic(topic)):
                return False
        return True

    def start_phase(self, phase):
        msg = self.Phase(phase=phase, reason="graph ready")
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.phase_pub.publish(msg)

    def progress(self) -> str:
        s, hf, ev, rl, rl_ev = self.stats, self.hf, self.eval, self.rl, self.rl_eval
        if rl is not None and rl.steps:
            spl = f"pi_RL SPL {rl_ev.spl:.2f} @ {rl_ev.steps}" if rl_ev else "pi_RL SPL -"
            return f"RL steps {rl.steps}  updates {rl.version}  {spl}"
        if s is None:
            return "waiting for the first step"
        timeouts = int(s.values[0]) if len(s.values) else 0
        labels = hf.labels if hf else s.labels  # the learner's count includes a resumed run's earlier labels
        right = f" (acc {hf.label_accuracy:.2f})" if hf and hf.labels else ""  # the oracle's or decoder's
        pb = f"B_PB {hf.purified_size} (acc {hf.purified_accuracy:.2f})" if hf and hf.purified_size else "B_PB 0"
        spl = f"pi_HF SPL {ev.spl:.2f} @ {ev.labels}" if ev else "pi_HF SPL -"
        return f"labels {labels}{right}  queries {s.queries}  timeouts {timeouts}  steps {s.steps}  {pb}  {spl}"

    def wait(self, seconds: float) -> None:
        """Take the graph's messages for `seconds`. The launcher's one thread does its ROS work between
        its checks: with a spin thread beside it, a test's launch now and then hung at its end, its
        nodes stopped but never its recorder (rclpy's executor shutdown beside a spinning thread has
        known races, ros2/rclpy#968)."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=left)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.shutdown()


def main(argv=None) -> int:
    sys.stdout, sys.stderr = ClosedPipeTolerant(sys.stdout), ClosedPipeTolerant(sys.stderr)
    args = parse_args(argv)
    try:
        refuse_unused(args)
        check_peers(args.peers)
        config = resumed_config(args) if args.resume else resolve_config(args)
        if config["run"].get("only") and args.domain_id is None:
            raise ConfigError("--only starts part of a run: give the run's --domain-id so the parts find each other")
        specs = selected(node_specs(config), config["run"].get("only", ""))
        taken = pathlib.Path(config["run"]["dir"])
        if taken.is_dir() and any(taken.iterdir()):
            raise ConfigError(f"{taken} already holds a run: give another --run-id (nothing was overwritten)")
        if short_of_room := disk_low(taken, args.min_free_mb):
            raise ConfigError(f"{short_of_room}: make room, or give another --out")
        build_task_table(config["sim"], f"--resume {args.resume}: its --urdf" if args.resume else "--urdf")
        load_decoder(config)
    except ConfigError as err:
        print(f"launch.py: error: {err}", file=sys.stderr)
        return 2
    if (pace := config["arbiter"]["human_pace_s"]) < 0.8:
        print(f"[launch] note: --human-pace {pace:g} s is shorter than an ErrP epoch (0.8 s)")
    try:
        lease = DomainLease(args.domain_id)
    except (RuntimeError, OSError) as err:  # every domain taken, or a lock directory this user cannot use
        print(f"launch.py: error: {err}", file=sys.stderr)
        return 1
    config["run"]["domain_id"] = lease.domain
    run_dir = pathlib.Path(config["run"]["dir"])
    try:
        (run_dir / "logs").mkdir(parents=True, exist_ok=False)
        (run_dir / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
        (run_dir / "params.yaml").write_text(yaml.safe_dump(params_yaml(config), sort_keys=False))
        for held in (run_dir, config["run"].get("resumed_from")):  # two runs going on from one would fork it
            if held:
                hold_run(pathlib.Path(held))
    except OSError as err:  # a read-only or someone else's --out
        print(f"launch.py: error: cannot write the run directory: {err}", file=sys.stderr)
        return 2
    os.environ["ROS_DOMAIN_ID"] = str(lease.domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET" if args.network or args.peers else "LOCALHOST"
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(ROOT / "scripts" / "fastdds.xml"))
    if args.peers:
        os.environ["ROS_STATIC_PEERS"] = args.peers.replace(",", ";")
    home = any(key == "recorder" for key, *_ in specs)  # the part that records the run also starts its phases
    interrupted = threading.Event()  # from here on a Ctrl-C stops the run as any stop does, its directory made
    signal.signal(signal.SIGINT, lambda *_: interrupted.set())
    signal.signal(signal.SIGTERM, lambda *_: interrupted.set())
    print(f"[launch] run {config['run']['id']} in {run_dir} (ROS_DOMAIN_ID={lease.domain})")

    graph = Graph(config, dict(os.environ))
    run_nodes = {f"{ns}/{name}": key for key, ns, name, _, _ in node_specs(config)}  # every part, wherever it runs
    monitor = Monitor(sorted({path.rsplit("/", 1)[0] for path in run_nodes}))

    def announce_status_changes():
        for change in monitor.status_changes():
            print(f"[launch] {change}", flush=True)

    faulthandler.register(signal.SIGUSR1)  # `kill -USR1 <pid>` prints where a stuck launcher is, even one frozen in C
    failed, hung, gone, low, reason = None, [], [], "", None
    try:
        for spec in specs:
            graph.start(*spec)
            print(f"[launch] started {spec[0]} (pid {graph.procs[spec[0]][0].pid})")
        t0 = time.time()
        learners = [LEARNER_STATS[key] for key, *_ in specs if key in LEARNER_STATS]
        ours = {key for key, *_ in specs}
        node_of_path = {path: key for path, key in run_nodes.items() if key in ours}
        paths = list(node_of_path)
        # with --only, the nodes elsewhere that this part cannot go on without: actors need the machine
        # that records the run, and that machine, running no actors itself, needs the actors' machines
        elsewhere = {p: key.startswith("actor_") for p, key in run_nodes.items() if p not in node_of_path}
        if home:
            local_actors = any(key.startswith("actor_") for key in node_of_path.values())
            needed = [] if local_actors else [p for p, is_actor in elsewhere.items() if is_actor]
            where, gone_verb = "the machines of its RL actors", "are"
        else:
            needed = [p for p, is_actor in elsewhere.items() if not is_actor]
            where, gone_verb = "the machine that records the run", "is"
        while not monitor.graph_ready(paths, home, learners):
            failed = graph.dead()[:1] or None
            if failed or interrupted.is_set() or time.time() - t0 > 60:
                waiting = "; ".join(monitor.not_ready(paths))
                reason = (None if failed else "interrupted" if interrupted.is_set() else
                          f"the graph did not come up in 60 s{' (' + waiting + ')' if waiting else ''}")
                break
            monitor.wait(0.1)
        if not failed and reason is None:
            monitor.wait(0.5 + (CALIBRATION_LEAD_S if args.calibrate else 0))  # the nodes' own endpoints match
            if home:
                first = "HF" if config["run"]["hf_phase"] else "RL"
                monitor.start_phase(getattr(monitor.Phase, f"PHASE_{first}"))
                print(f"[launch] graph up in {time.time() - t0:.1f} s; phase {first} started", flush=True)
            else:
                print(f"[launch] {len(specs)} nodes up in {time.time() - t0:.1f} s; joined the run in "
                      f"ROS_DOMAIN_ID={lease.domain}", flush=True)
            t_start, last_print, last_look, disk_looked = time.time(), 0.0, time.monotonic(), 0.0
            expecting_since, hinted, tail_until = None, False, None
            while True:
                announce_status_changes()  # before the stop: a status that came with it is shown
                if monitor.done_reason and args.calibrate and tail_until is None:
                    tail_until = time.time() + CALIBRATION_TAIL_S
                    print(f"[launch] {monitor.done_reason}: recording {CALIBRATION_TAIL_S:g} s more of the EEG, "
                          "for the last action's epoch", flush=True)
                if monitor.done_reason and (tail_until is None or time.time() >= tail_until):
                    reason = monitor.done_reason
                    break
                failed = graph.dead()[:1] or None
                if failed:
                    break
                if time.monotonic() - last_look > 1.0:
                    monitor.excuse_silence()
                last_look = time.monotonic()
                hung = [node_of_path[p] for p in monitor.hung(paths, args.hung_after)] if args.hung_after else []
                if hung:
                    reason = f"{hung[0]} sent no status for {args.hung_after:g} s (hung)"
                    graph.procs[hung[0]][0].kill()  # it would not act on a polite stop either
                    break
                expecting = needed and (monitor.rl_started or not home)  # the HF phase needs no actors
                if expecting and not hinted:
                    expecting_since = expecting_since or time.time()
                    if time.time() - expecting_since > UNHEARD_HINT_S:
                        hinted = True
                        if not monitor.heard_any(needed):
                            print(f"[launch] nothing heard in {UNHEARD_HINT_S:g} s from {where} (the run's "
                                  f"{', '.join(run_nodes[p] for p in needed)}): start them with the same run "
                                  f"options and --domain-id {lease.domain}; if they run, this machine cannot "
                                  f"reach theirs (--network, or --peers HOST where there is no multicast)", flush=True)
                gone = monitor.all_silent(needed, args.hung_after) if expecting and args.hung_after else []
                if gone:
                    reason = (f"the run's {', '.join(run_nodes[p] for p in gone)} sent no status for "
                              f"{args.hung_after:g} s: {where} {gone_verb} gone or cut off")
                    break
                if args.min_free_mb and time.monotonic() - disk_looked >= 1.0:
                    disk_looked = time.monotonic()
                    low = disk_low(run_dir, args.min_free_mb)
                    if low:
                        reason = f"{low}: stopped before it fills, so that the log and the checkpoints finish whole"
                        break
                if interrupted.is_set():
                    reason = "interrupted"
                    break
                if args.timeout and time.time() - t_start > args.timeout:
                    reason = f"--timeout {args.timeout:g} s reached"
                    break
                if not args.quiet and time.time() - last_print >= 1.0:
                    print(f"[launch] {time.time() - t_start:6.1f} s  {monitor.progress()}", flush=True)
                    last_print = time.time()
                monitor.wait(0.05)
    finally:
        print(f"[launch] stopping: {reason or (failed and f'{failed[0]} died')}", flush=True)
        deadline = time.time() + 2.0  # a finished run's last stats can trail its DONE on a loaded machine
        while monitor.done_reason and not monitor.final_stats_seen() and time.time() < deadline:
            monitor.wait(0.05)
        monitor.wait(0.3)  # in-flight messages reach the recorder
        announce_status_changes()  # what the nodes said while the run was ending
        monitor.close()
        graph.stop([key for key in graph.procs if key != "recorder"])
        graph.stop([key for key in graph.procs if key == "recorder"])
    if failed:
        code = graph.procs[failed[0]][0].returncode
        print(f"[launch] node '{failed[0]}' exited with code {code}; last lines of its log:\n{graph.tail(failed[0])}",
              file=sys.stderr)
    if hung:
        print(f"[launch] node '{hung[0]}' hung and was killed; last lines of its log:\n{graph.tail(hung[0])}",
              file=sys.stderr)
    stopped_by_fault = failed or hung or gone or low or (reason and reason.startswith("the graph"))
    exit_code = 1 if stopped_by_fault else 130 if reason == "interrupted" else 0
    if not home:
        print(f"[launch] stopped: {reason or f'{failed[0]} died'} (the run's log is where its recorder runs)")
        return exit_code
    from bci_learning.mcap_log import is_finished, left_out, recover
    from bci_learning.run_summary import report, summarize, to_json
    mcap, stop_reason = run_dir / "run.mcap", reason or f"{failed[0]} died"
    if not mcap.exists():  # stopped while the nodes were still starting (on a slow machine, still importing)
        summary = {"run_id": config["run"]["id"], "stop_reason": stop_reason, "mcap": None,
                   "truncated": False, "recovered": False, "messages": 0, "labels": 0}
        (run_dir / "summary.json").write_text(to_json(summary, indent=2))
        print(f"[launch] stopped before the recorder opened {mcap}: no log; summary: {run_dir / 'summary.json'}")
        return exit_code
    recovered = not is_finished(mcap)
    if recovered:
        damaged = []
        try:
            count = recover(run_dir, damaged=damaged)
            print(f"[launch] the recorder did not finish {mcap}: rewrote the {count} messages it had flushed "
                  f"(the torn file is kept as run.mcap.killed){left_out(damaged)}", file=sys.stderr)
        except OSError as err:
            recovered, exit_code = False, 1
            print(f"[launch] the recorder did not finish {mcap}, and it could not be rewritten as a finished bag "
                  f"({err}): it is as the recorder left it, which scripts/inspect_log.py reads as it is; once "
                  f"there is room: python scripts/inspect_log.py recover {run_dir}", file=sys.stderr)
    try:
        summary = summarize(run_dir)
    except Exception as err:  # a run without a readable log still ends with a clear message
        print(f"[launch] could not read {mcap}: {err}", file=sys.stderr)
        return 1
    summary.update({"run_id": config["run"]["id"], "stop_reason": stop_reason,
                    "recovered": recovered})
    try:
        (run_dir / "summary.json").write_text(to_json(summary, indent=2))
    except OSError as err:  # the figures are not lost with the file: printed whole, as JSON
        exit_code = 1
        (run_dir / "summary.json").unlink(missing_ok=True)
        print(f"[launch] could not write {run_dir / 'summary.json'} ({err}); the summary follows", file=sys.stderr)
        print(to_json({k: v for k, v in summary.items() if k not in ("topics", "curves", "phases")}, indent=2))
    else:
        print(report(summary, topics=False))
        print(f"[launch] summary: {run_dir / 'summary.json'} (all of it: python scripts/inspect_log.py {run_dir})")
    print(f"[launch] MCAP log: {summary['mcap']}")
    return exit_code


if __name__ == "__main__":
    sys.exit(main())
