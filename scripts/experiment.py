#!/usr/bin/env python3
"""Experiments of the paper, run with the in-process driver (the graph's cores, no DDS).

    python scripts/experiment.py hf            # accuracy 0.6 / 1000 labels and 0.7 / 300 labels,
                                               # full / no AQ / no PB, 10 seeds -> docs/RESULTS.md
    python scripts/experiment.py hf --quick    # a small version (CI): checks that it runs
    python scripts/experiment.py grid          # the eps_AQ x eps_PB grid search
    python scripts/experiment.py hf --json     # print the table's figures as JSON
    python scripts/experiment.py coverage --accuracy 0.85 --labels 700 --variant no_aq
                                               # where the labels were asked and where greedy pi_HF is
                                               # right: labelled states vs the rest, by steps to the goal
    python scripts/experiment.py budget        # pi_HF (full method) over accuracies x label budgets,
                                               # against the bits the labels can carry
    python scripts/experiment.py capacity      # F-hat fitted to the ground truth of every state:
                                               # can the network represent pi_HF at all?
    python scripts/experiment.py ceiling       # the most confidence eq. 4 lets F-hat reach where its
                                               # labels are mixed, against eps_AQ and eps_PB
    python scripts/experiment.py offline --labels 1000 --accuracy 1.0 --seeds 4
                                               # F-hat fitted to labels drawn at random on the shortest
                                               # paths: how many the network needs, asked anywhere
    python scripts/experiment.py paper         # the reaching figures: Active HF+RL, no AQ, no PB,
                                               # Akinola et al. 2019, RL sparse, RL rich; SPL vs RL steps, 10 seeds
    python scripts/experiment.py paper --task navigation
                                               # the navigation figure: Active HF+RL at 0.7 / 450 and
                                               # 0.6 / 1000 labels, Akinola et al. 2019, RL sparse, RL rich
    python scripts/experiment.py random --task navigation
                                               # how often a uniform random policy reaches the goal
    python scripts/experiment.py subjects      # the EEG path per simulated subject S1..S6:
                                               # calibration, decoded feedback, pi_HF, pi_RL

CSV and PNG go to docs/results/ (or --out); the figures of the table are measured here. Each
finished run's row is kept in BCI_CACHE_DIR/experiments (JobCache): a stopped sweep, run again,
goes on from the runs it had not finished; --fresh runs every one again.
"""
import argparse
import contextlib
import csv
import hashlib
import json
import multiprocessing
import os
import pathlib
import platform
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
from workspace import HelpFormatter, finite_float, given, output_folder, reenter  # noqa: E402

reenter(__file__)

import numpy as np  # noqa: E402
from bci_learning.run_summary import to_json  # noqa: E402
from bci_sim.table_env import cache_dir  # noqa: E402

# simulated accuracy C -> label budget K (paper, Experiments)
SETTINGS = {"reaching": {0.6: 1000, 0.7: 300}, "navigation": {0.6: 1000, 0.7: 450}}
VARIANTS = ("full", "no_aq", "no_pb")
# the lines of the paper's figures 3 and 4 (ablations on reaching only, as there), and Akinola et al. 2019
RL_METHODS = {"reaching": ("active_hf_rl", "no_aq", "no_pb", "akinola2019", "rl_sparse", "rl_rich"),
              "navigation": ("active_hf_rl", "akinola2019", "rl_sparse", "rl_rich")}
RL_BASELINES = ("rl_sparse", "rl_rich")  # no feedback at all
RL_STEPS = {"reaching": 100_000, "navigation": 60_000}  # default t_RL
# budget: accuracies x label budgets of the full method (quick: a corner of it)
BUDGET_GRID = {"accuracies": (0.6, 0.7, 0.8, 0.9, 1.0), "labels": (100, 300, 1000, 3000)}
BUDGET_QUICK = {"accuracies": (0.7, 1.0), "labels": (20, 40)}
# grid: eps_AQ x eps_PB (quick: two pairs)
EPS_GRID = {"eps_aq": (0.3, 0.4, 0.5, 0.6, 0.7), "eps_pb": (0.4, 0.5, 0.6, 0.7)}
EPS_QUICK = {"eps_aq": (0.3, 0.5), "eps_pb": (0.5,)}
# The options that change what each experiment measures. Given to one that does not read it, an
# option is refused: `hf --accuracy 0.8` would otherwise measure the paper's settings unsaid.
# --json, --workers and --fresh change only how, and pass everywhere; --out is read by those that
# write files (the others print their figures and write nothing).
STAGE2_READS = ("task", "urdf", "eps_aq", "eps_pb", "updates_per_label", "seeds", "first_seed")
READS = {
    "hf": (*STAGE2_READS, "setting", "human_pace", "quick", "out"),
    "budget": (*STAGE2_READS, "quick", "out"),
    "grid": ("task", "urdf", "updates_per_label", "seeds", "first_seed", "setting", "quick", "out"),
    "coverage": (*STAGE2_READS, "accuracy", "labels", "variant"),
    "capacity": ("urdf",),
    "ceiling": ("eps_aq", "eps_pb"),
    "offline": ("urdf", "accuracy", "labels", "seeds", "first_seed"),
    "paper": ("task", "urdf", "eps_aq", "eps_pb", "seeds", "first_seed", "setting", "method", "rl_steps", "sil_updates",
              "ppo_lr", "quick", "out"),
    "subjects": ("folds", "rl_steps", "eps_aq", "eps_pb", "quick", "out"),
    "random": ("task", "urdf", "seeds"),
}


def readers(option: str) -> str:
    """The experiments that read `option`, for its help line."""
    return ", ".join(what for what, options in READS.items() if option in options)


def configs(accuracy, labels, variant, seed, eps_aq, eps_pb, human_pace_s, task="reaching", updates_per_label=None,
            urdf=""):
    from bci_learning.driver import HFRunConfig
    from bci_learning.gating import GateConfig
    from bci_learning.hf_learning import HFConfig
    gate = GateConfig(eps_aq=eps_aq, active_query=variant != "no_aq", human_pace_s=human_pace_s)
    hf = HFConfig(label_budget=labels, eps_pb=eps_pb, purified_buffer=variant != "no_pb",
                  **({} if updates_per_label is None else {"updates_per_label": updates_per_label}))
    return HFRunConfig(task=task, urdf=urdf, seed=seed, accuracy=accuracy, gate=gate, hf=hf, max_steps=50 * labels)


def one_run(job: dict) -> dict:
    from bci_learning.driver import run_hf  # torch on one thread: the driver sees to it
    t0 = time.time()
    config = configs(**job)
    r = run_hf(config)
    return {**job, "spl": r.spl, "goal_rate": r.goal_rate, "labels_used": r.labels, "queries": r.queries,
            "revisit_queries": r.revisit_queries, "steps": r.steps, "episodes": r.episodes,
            "queries_per_step": r.queries / max(r.steps, 1), "human_time_s": r.queries * job["human_pace_s"],
            "purified_size": r.purified_size, "purified_accuracy": r.purified_accuracy,
            "label_accuracy": r.label_accuracy, "wall_s": time.time() - t0, "curve": [(n, s) for n, s, _ in r.curve]}


def paper_run(job: dict) -> dict:
    """One line of the paper's figures: pi_HF (unless a baseline without it), then PPO + SIL; or
    the baseline of Akinola et al. 2019 (its feedback policy mixed into PPO, no SIL)."""
    from bci_learning.akinola2019 import BaselineConfig
    from bci_learning.driver import RLRunConfig, run_hf, run_rl
    from bci_learning.ppo import PPOConfig
    t0 = time.time()
    method, hf, hf_spl, label_accuracy, task = job["method"], None, float("nan"), float("nan"), job["task"]
    ppo, akinola = job["ppo"], None
    if method == "akinola2019":
        ppo, akinola = {**ppo, "sil_updates": 0}, BaselineConfig()
    elif method not in RL_BASELINES:
        variant = {"active_hf_rl": "full"}.get(method, method)
        r = run_hf(configs(job["accuracy"], job["labels"], variant, job["seed"], job["eps_aq"], job["eps_pb"], 1.0,
                           task, urdf=job["urdf"]))
        hf, hf_spl, label_accuracy = r.policy, r.spl, r.label_accuracy
    rl = run_rl(RLRunConfig(task=task, urdf=job["urdf"], seed=job["seed"],
                            reward="rich" if method == "rl_rich" else "sparse",
                            ppo=PPOConfig(total_steps=job["rl_steps"], **ppo), eval_every=job["eval_every"],
                            akinola=akinola, accuracy=job["accuracy"] or 0.0), hf)
    if akinola is not None:  # its labels are one per step while the feedback policy acts; its "pi_HF" is argmax F
        job = {**job, "labels": rl.labels}
        hf_spl = rl.feedback_spl
    return {**job, "hf_spl": hf_spl, "label_accuracy": label_accuracy, "rl_spl": rl.spl, "rl_steps_used": rl.steps,
            "episodes": rl.episodes, "guided_goals": rl.guided_goals, "rl_goals": rl.rl_goals,
            "wall_s": time.time() - t0, "curve": [(n, s) for n, s, _ in rl.curve]}


def subject_run(job: dict) -> dict:
    """One simulated subject through all of Algorithm 1: 20 calibration sessions, the decoder
    (the better of EEGNet and xDAWN by cross-validation), K labels decoded from its EEG
    (online path), pi_HF, then PPO + SIL guided by it."""
    import torch
    from bci_eeg.decoder import better_classifier, calibrate, cross_validate, epochs_from_recordings
    from bci_eeg.online import SimulatedEegJudge
    from bci_eeg.recordings import simulate_session
    from bci_eeg.subjects import SUBJECTS
    from bci_learning.driver import RLRunConfig, run_hf, run_rl
    from bci_learning.ppo import PPOConfig
    from bci_sim.tasks import make_env
    torch.set_num_threads(1)
    t0 = time.time()
    subject = SUBJECTS[job["subject"]]
    raws = [simulate_session(subject, s) for s in range(job["sessions"])]
    X, y, _, _ = epochs_from_recordings(raws)
    cv = cross_validate(X, y, folds=job["folds"], seed=job["seed"])
    kind = better_classifier(cv)
    decoder = calibrate(raws, kind, folds=0, seed=job["seed"])
    truth = make_env("reaching").table.optimal
    judge = SimulatedEegJudge(truth, subject, decoder)
    hf = run_hf(configs(0.0, job["labels"], "full", job["seed"], job["eps_aq"], job["eps_pb"], 1.0), judge)
    rl = run_rl(RLRunConfig(seed=job["seed"], ppo=PPOConfig(total_steps=job["rl_steps"]),
                            eval_every=max(job["rl_steps"] // 10, 512)), hf.policy)
    return {**job, "errp_uv": subject.errp_uv, "epochs": len(y), "decoder": kind,
            **{f"{m}_{k}": v for m, scores in cv.items() for k, v in scores.items() if k != "train_s_per_fold"},
            "online_label_accuracy": hf.label_accuracy, "hf_spl": hf.spl, "purified_accuracy": hf.purified_accuracy,
            "rl_spl": rl.spl, "guided_goals": rl.guided_goals, "wall_s": time.time() - t0}


def subjects_markdown(rows, command, machine_s) -> str:
    header = ["subject", "ErrP (uV)", "epochs", "EEGNet CV acc / bal. acc / AUC", "xDAWN CV acc / bal. acc / AUC",
              "decoder", "decoded label accuracy (online)", "pi_HF SPL", "B_PB accuracy", "pi_RL SPL"]
    cv = lambda r, m: f"{r[m + '_accuracy']:.2f} / {r[m + '_balanced_accuracy']:.2f} / {r[m + '_roc_auc']:.2f}"
    body = [[r["subject"], f"{r['errp_uv']:g}", r["epochs"], cv(r, "eegnet"), cv(r, "xdawn_ts_lr"), r["decoder"],
             f"{r['online_label_accuracy']:.2f}", f"{r['hf_spl']:.3f}", f"{r['purified_accuracy']:.2f}",
             f"{r['rl_spl']:.3f}"] for r in rows]
    return md_report(command, machine_s, header, body)


def cpu_model() -> str:
    """The CPU's name: torch picks its float kernels for it, so runs agree to the digit only on one
    kind (docs/RESULTS.md, "One machine, one run")."""
    return next((line.split(":", 1)[1].strip() for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines()
                 if line.startswith("model name")), platform.processor())


def md_report(command: str, machine_s: float, header: list, body: list) -> str:
    """The command line, the machine and the wall time, then a markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in body]
    reused = f" ({CACHE.reused} runs from the cache of an earlier invocation)" if CACHE.reused else ""
    return (f"Command: `{command}`; {machine_s:.0f} s of wall time on {os.cpu_count()} cores of {cpu_model()}"
            f"{reused}.\n\n" + "\n".join(lines) + "\n")


def paper_plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    accs = sorted({r["accuracy"] for r in rows if r["method"] not in RL_BASELINES}) or [None]
    task = rows[0]["task"]
    fig, axes = plt.subplots(1, len(accs), figsize=(6 * len(accs), 4), squeeze=False)
    for ax, acc in zip(axes[0], accs):
        for i, method in enumerate(RL_METHODS[task]):
            group = [r for r in rows if r["method"] == method and (r["accuracy"] == acc or method in RL_BASELINES)]
            if not group:
                continue
            xs = sorted({n for r in group for n, _ in r["curve"]})
            ys = np.array([np.interp(xs, *zip(*r["curve"])) for r in group])
            mean, third = ys.mean(0), ys.std(0) / 3
            line, = ax.plot(xs, mean, label=method.replace("_", " "), color=f"C{i}")
            ax.fill_between(xs, mean - third, mean + third, alpha=0.2, color=f"C{i}")
            hf = [r["hf_spl"] for r in group if r["hf_spl"] == r["hf_spl"]]
            if hf:
                ax.axhline(np.mean(hf), ls="--", lw=1, color=line.get_color())
        ax.set(title=task + (f", accuracy {acc}" if acc else ""), xlabel="RL steps",
               ylabel="SPL (greedy pi_RL, all starts)", ylim=(-0.02, 1.02))
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def paper_table(rows) -> list:
    out = []
    for method in RL_METHODS[rows[0]["task"]]:
        for acc in sorted({r["accuracy"] for r in rows if r["method"] == method}, key=lambda a: a or 0):
            group = [r for r in rows if r["method"] == method and r["accuracy"] == acc]
            out.append({"method": method, "accuracy": acc,
                        "labels": round(float(np.mean([r["labels"] for r in group]))),
                        "rl_steps": group[0]["rl_steps"], "seeds_spl_0.9": sum(r["rl_spl"] >= 0.9 for r in group),
                        "guided_goals": float(np.mean([r["guided_goals"] for r in group])),
                        **group_stats(group, ("rl_spl", "hf_spl"))})
    return out


def paper_markdown(summary, command, machine_s) -> str:
    header = ["method", "C", "labels", "seeds", "final pi_RL SPL", "seeds with SPL >= 0.9",
              "pi_HF SPL (Akinola: argmax F)", "goals while pi_HF acted", "RL steps", "compute (s)"]
    body = []
    for e in summary:
        feedback, guided = e["method"] not in RL_BASELINES, e["method"] not in RL_BASELINES + ("akinola2019",)
        body.append([e["method"].replace("_", " "), e["accuracy"] if feedback else "-",
                     e["labels"] if feedback else "-", e["seeds"],
                     pm(e, "rl_spl"), e["seeds_spl_0.9"],
                     f"{e['hf_spl']:.3f}" if feedback else "-", f"{e['guided_goals']:.1f}" if guided else "-",
                     e["rl_steps"], f"{e['wall_s']:.0f}"])
    return md_report(command, machine_s, header, body)


def publish(out: pathlib.Path, name: str, quick: bool, rows, text: str, as_json, section=None, plot=None) -> None:
    """CSV (and plot) of one experiment under results/, its table (or JSON) printed; a full
    run also replaces its section of RESULTS.md (section: text -> markdown)."""
    name = f"{name}_quick" if quick else name
    write_csv(rows, out / "results" / f"{name}.csv")
    if plot:
        plot(rows, out / "results" / f"{name}.png")
    print(to_json(as_json, indent=2) if as_json is not None else text)
    if section and not quick:
        write_section(out / "RESULTS.md", name, section(text))


def result_name(base: str, task: str, urdf: str) -> str:
    """An experiment's file stem under results/ and its section of RESULTS.md, naming the task
    and the robot where they are not the defaults (reaching, the task's own robot)."""
    robot = "_".join(pathlib.Path(urdf).with_suffix("").parts[-2:]) if urdf else ""
    return "_".join(part for part in (base, "" if task == "reaching" else task, robot) if part)


def write_section(path: pathlib.Path, name: str, text: str) -> None:
    """Replace one subcommand's section of RESULTS.md, keeping the others."""
    begin, end = f"<!-- {name} -->", f"<!-- /{name} -->"
    old = path.read_text() if path.exists() else "# Results\n"
    block = f"{begin}\n{text}{end}\n"
    if begin in old:
        head, rest = old.split(begin, 1)
        new = head + block + rest.split(end, 1)[1].lstrip("\n")
    else:
        new = old.rstrip("\n") + "\n\n" + block
    path.write_text(new)


def free_states(table) -> np.ndarray:
    """The states an episode can be in that have a path to the goal."""
    from bci_sim.grid import UNREACHABLE
    return np.flatnonzero(~table.collision & (table.dist != UNREACHABLE))


def coverage_run(job: dict) -> dict:
    """After one run: is greedy pi_HF's action optimal in the states the labels came from, and
    in the rest of the free grid? And by distance to the goal (four bands from the goal to the
    farthest start): where were the labels asked, where is greedy pi_HF right on the start
    cells' shortest paths, and where does F-hat judge every optimal action bad with a confidence
    at or above eps_AQ (so that active query would not ask about it, and no label corrects it)?
    Separates fitting the feedback from asking in enough places."""
    import torch
    from bci_learning import edl
    from bci_learning.driver import run_hf
    from bci_learning.gating import unsure
    from bci_sim.grid import UNREACHABLE, states_on_shortest_paths
    from bci_sim.tasks import make_env
    torch.set_num_threads(1)
    t0 = time.time()
    r = run_hf(configs(**job))
    env = make_env(job["task"], urdf=job["urdf"])
    table = env.table
    greedy_right = table.optimal[np.arange(len(table.dist)), r.policy.greedy(table.observation)]
    free = free_states(table)
    right = greedy_right[free]
    labelled = np.isin(free, r.learner.buffer.state_ids)
    width = int(np.ceil(table.dist[env.starts].max() / 4))
    on_paths = states_on_shortest_paths(table.next_state, table.optimal, env.starts)
    on_paths = on_paths[~table.goal[on_paths]]
    path_right, path_dist = greedy_right[on_paths], table.dist[on_paths]
    evidence = r.policy.evidence(table.observation[on_paths])
    sure_bad = (edl.p_good(evidence) < 0.5) & ~unsure(edl.confidence(evidence), job["eps_aq"])
    path_sure_wrong = np.all(sure_bad | ~table.optimal[on_paths], axis=1)
    label_dist = table.dist[r.learner.buffer.state_ids]
    bands = {}
    for lo in range(0, 4 * width, width):
        hi = lo + width if lo < 3 * width else UNREACHABLE  # the last band takes every state farther away
        on_band = (path_dist >= lo) & (path_dist < hi)
        bands[f"{lo}-{hi - 1}" if hi < UNREACHABLE else f"{lo}+"] = {
            "labels": int(((label_dist >= lo) & (label_dist < hi)).sum()),
            "greedy_right_on_paths": float(path_right[on_band].mean()),
            "sure_wrong_on_paths": float(path_sure_wrong[on_band].mean())}
    return {**job, "labels_used": r.labels, "steps": r.steps, "spl": r.spl, "goal_rate": r.goal_rate,
            "free_states": len(free), "labelled_states": int(labelled.sum()),
            "greedy_right_labelled": float(right[labelled].mean()) if labelled.any() else float("nan"),
            "greedy_right_elsewhere": float(right[~labelled].mean()), "by_steps_to_goal": bands,
            "wall_s": time.time() - t0}


def coverage_summary(rows: list) -> dict:
    """Means over the seeds of coverage_run, the bands' label counts as fractions of the labels."""
    bands = {band: {"label_fraction": mean_std(r["by_steps_to_goal"][band]["labels"] / max(r["labels_used"], 1)
                                               for r in rows)[0],
                    **{key: mean_std(r["by_steps_to_goal"][band][key] for r in rows)[0]
                       for key in ("greedy_right_on_paths", "sure_wrong_on_paths")}}
             for band in rows[0]["by_steps_to_goal"]}
    keys = ("spl", "goal_rate", "labels_used", "greedy_right_labelled", "greedy_right_elsewhere")
    return {"accuracy": rows[0]["accuracy"], "labels": rows[0]["labels"], "variant": rows[0]["variant"],
            **group_stats(rows, keys), "by_steps_to_goal": bands,
            "runs": [{k: r[k] for k in ("seed", "spl", "labels_used", "by_steps_to_goal")} for r in rows]}


def fit_f_hat(env, states, actions, labels, seed: int, updates: int = 4000, batch: int = 256):
    """F-hat (the same net, eq. 4 at lambda = 1) fitted offline to the triples (s, a, f); its greedy policy."""
    import torch
    from bci_learning import edl
    from bci_learning.hf_learning import HFConfig, make_net
    from bci_learning.nets import flatten
    from bci_learning.policies import HFPolicy
    from bci_learning.weights import message_fields
    torch.set_num_threads(1)
    low, high = env.observation_bounds()
    net = make_net(low, high, env.action_space.n, HFConfig().hidden, seed)
    optimizer = torch.optim.Adam(net.parameters(), lr=3e-3)
    rng = np.random.default_rng(seed)
    obs, actions, labels = (torch.as_tensor(x) for x in (env.table.observation[states], actions, labels))
    for _ in range(updates):
        i = torch.as_tensor(rng.integers(len(states), size=batch))
        loss = edl.edl_loss(net(obs[i]), actions[i], labels[i].long(), 1.0)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    policy = HFPolicy(len(low), env.action_space.n)
    policy.load(0, *message_fields(flatten(net)))
    return policy


def capacity(urdf: str = "", seed: int = 0) -> dict:
    """F-hat trained on the oracle's ground truth for every action of every free state: if
    greedy pi_HF then solves the task, the network can represent it and what limits pi_HF is
    the feedback (how much, where, how noisy)."""
    from bci_sim.tasks import make_env
    env = make_env("reaching", urdf=urdf)
    t = env.table
    free = free_states(t)
    states, actions = (a.ravel() for a in np.meshgrid(free, np.arange(6), indexing="ij"))
    policy = fit_f_hat(env, states, actions, t.optimal[states, actions], seed)
    greedy = policy.greedy(t.observation[free])
    return {"free_states": len(free), "greedy_optimal": float(t.optimal[free, greedy].mean()),
            "spl": env.evaluate(policy.greedy)["spl"]}


def offline_run(job: dict) -> dict:
    """F-hat fitted offline to `labels` triples drawn uniformly from the states on the start
    cells' shortest paths, judged by the noisy oracle: how many labels the network needs when
    where to ask is not the question (no active query, no purified buffer)."""
    from bci_eeg.oracle import NoisyOracle
    from bci_sim.grid import states_on_shortest_paths
    from bci_sim.reaching import ACTION_NAMES
    from bci_sim.tasks import make_env
    t0 = time.time()
    env = make_env("reaching", urdf=job["urdf"])
    t = env.table
    on_paths = states_on_shortest_paths(t.next_state, t.optimal, env.starts)
    rng = np.random.default_rng(job["seed"])
    states, actions = rng.choice(on_paths, job["labels"]), rng.integers(env.action_space.n, size=job["labels"])
    oracle = NoisyOracle(t.optimal, job["accuracy"], job["seed"])
    labels = np.array([oracle.judge(q, s, a).label for q, (s, a) in enumerate(zip(states, actions))])
    policy = fit_f_hat(env, states, actions, labels, job["seed"])
    greedy = policy.greedy(t.observation[on_paths])
    wrong = ~t.optimal[on_paths, greedy] & ~t.goal[on_paths]
    cfg = env.config
    return {**job, "path_states": len(on_paths), "greedy_optimal_on_paths": float(1 - wrong.mean()),
            "spl": env.evaluate(policy.greedy)["spl"], "wall_s": time.time() - t0,
            "wrong": [f"{ACTION_NAMES[a]} at cell {cfg.index_cell(s)}, {t.dist[s]} step{'s' * bool(t.dist[s] != 1)} "
                      "from the goal" for s, a in zip(on_paths[wrong], greedy[wrong])]}


class JobCache:
    """Each finished run's row on disk, keyed by its job, the function that ran it and everything
    the result depends on (this script, the three packages' code, the libraries' versions, the
    CPU): a sweep that was stopped, run again, goes on from the runs it had not finished. The
    same seed and config give the same run on one machine (tests/test_driver.py), so a row from
    the cache is the row the run would give again."""

    def __init__(self, root):
        self.root, self.fresh, self.reused = root, False, 0  # fresh: --fresh, set by main()
        self._code = None

    def code(self) -> str:
        if self._code is None:
            import importlib.metadata
            import bci_eeg
            import bci_learning
            import bci_sim
            digest = hashlib.sha256(pathlib.Path(__file__).read_bytes())
            for package in (bci_eeg, bci_learning, bci_sim):
                for path in sorted(pathlib.Path(package.__file__).parent.glob("*.py")):
                    digest.update(path.name.encode() + path.read_bytes())
            for lib in ("torch", "numpy", "scipy", "mne", "pybullet", "pyriemann", "scikit-learn"):
                digest.update(f"{lib} {importlib.metadata.version(lib)}".encode())
            digest.update(f"{cpu_model()} {os.environ.get('ATEN_CPU_CAPABILITY', '')}".encode())
            self._code = digest.hexdigest()
        return self._code

    def path(self, fn, job: dict) -> pathlib.Path:
        key = json.dumps([fn.__name__, job, self.code()], sort_keys=True, default=str)
        return self.root / f"{fn.__name__}-{hashlib.sha256(key.encode()).hexdigest()[:24]}.json"

    def get(self, fn, job: dict):
        path = self.path(fn, job)
        if self.fresh or not path.is_file():
            return None
        self.reused += 1
        return json.loads(path.read_text())

    def put(self, fn, job: dict, row: dict) -> dict:
        """Store the row; returns it as get() will (numpy values as Python's), so that a sweep's
        CSV is the same whether its rows were run now or before."""
        text = json.dumps(row, default=lambda v: v.tolist())  # NaN stays NaN: the file is read back here only
        path = self.path(fn, job)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(text)
        os.replace(tmp, path)
        return json.loads(text)


CACHE = JobCache(cache_dir() / "experiments")


def run_all(jobs, workers, fn=one_run):
    """fn over the jobs, in that order, each row kept in CACHE as it comes; one worker runs them
    in this process (no pool to start)."""
    rows = [CACHE.get(fn, job) for job in jobs]
    todo = [i for i, row in enumerate(rows) if row is None]
    if len(todo) < len(jobs):
        print(f"[experiment] {len(jobs) - len(todo)} of {len(jobs)} runs from the cache in {CACHE.root} "
              f"(--fresh runs them again)", file=sys.stderr)
    with contextlib.ExitStack() as stack:
        if workers > 1 and len(todo) > 1:
            pool = stack.enter_context(multiprocessing.get_context("spawn").Pool(min(workers, len(todo))))
            results = pool.imap(fn, [jobs[i] for i in todo], chunksize=1)
        else:
            results = map(fn, [jobs[i] for i in todo])
        for i, row in zip(todo, results):
            rows[i] = CACHE.put(fn, jobs[i], row)
    return rows


def mean_std(values):
    v = np.asarray([x for x in values if x == x], float)  # NaN-free
    return (float(v.mean()), float(v.std())) if len(v) else (float("nan"), float("nan"))


def pm(e: dict, key: str) -> str:
    """A table's "mean ± std" cell; "-" where no seed has the figure (no B_PB without a purified buffer)."""
    return "-" if e[key] != e[key] else f"{e[key]:.3f} ± {e[key + '_std']:.3f}"


def group_stats(group: list, keys) -> dict:
    """What every summary row holds for its runs: seeds, compute time, mean and std of `keys`."""
    stats = {"seeds": len(group), "wall_s": sum(r["wall_s"] for r in group)}
    for key in keys:
        stats[key], stats[key + "_std"] = mean_std(r[key] for r in group)
    return stats


def table(rows) -> list:
    out = []
    for acc in sorted({r["accuracy"] for r in rows}):
        for variant in VARIANTS:
            group = [r for r in rows if r["accuracy"] == acc and r["variant"] == variant]
            if not group:
                continue
            out.append({"accuracy": acc, "labels": group[0]["labels"], "variant": variant,
                        "success_seeds": sum(r["spl"] > 0 for r in group),
                        **group_stats(group, ("spl", "goal_rate", "label_accuracy", "purified_accuracy", "queries",
                                              "revisit_queries", "steps", "episodes", "queries_per_step",
                                              "human_time_s"))})
    return out


def plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    accs = sorted({r["accuracy"] for r in rows})
    fig, axes = plt.subplots(1, len(accs), figsize=(6 * len(accs), 4), squeeze=False)
    for ax, acc in zip(axes[0], accs):
        for variant in VARIANTS:
            group = [r for r in rows if r["accuracy"] == acc and r["variant"] == variant]
            if not group:
                continue
            xs = sorted({n for r in group for n, _ in r["curve"]})
            ys = np.array([[dict(r["curve"]).get(x, r["curve"][-1][1]) for x in xs] for r in group])
            mean, third = ys.mean(0), ys.std(0) / 3
            ax.plot(xs, mean, label=variant.replace("_", " "))
            ax.fill_between(xs, mean - third, mean + third, alpha=0.2)
        ax.set(title=f"pi_HF, accuracy {acc}", xlabel="labels", ylabel="SPL (greedy, all starts)", ylim=(-0.02, 1))
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def budget_table(rows) -> list:
    from bci_eeg.oracle import bits_per_label
    out = []
    for acc in sorted({r["accuracy"] for r in rows}):
        for k in sorted({r["labels"] for r in rows if r["accuracy"] == acc}):
            group = [r for r in rows if (r["accuracy"], r["labels"]) == (acc, k)]
            out.append({"accuracy": acc, "labels": k, "bits": k * bits_per_label(acc),
                        "success_seeds": sum(r["spl"] > 0 for r in group),
                        **group_stats(group, ("spl", "goal_rate", "purified_accuracy", "steps"))})
    return out


def budget_markdown(summary, command, machine_s) -> str:
    header = ["C", "K", "bits the labels can carry", "seeds", "pi_HF SPL", "seeds with SPL > 0",
              "pi_HF goal rate (acting)", "B_PB accuracy", "steps", "compute (s)"]
    body = [[e["accuracy"], e["labels"], f"{e['bits']:.0f}", e["seeds"], pm(e, "spl"),
             e["success_seeds"], pm(e, "goal_rate"),
             f"{e['purified_accuracy']:.3f}", f"{e['steps']:.0f}", f"{e['wall_s']:.0f}"] for e in summary]
    return md_report(command, machine_s, header, body)


def budget_plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from bci_eeg.oracle import bits_per_label
    fig, (by_k, by_bits) = plt.subplots(1, 2, figsize=(12, 4))
    for i, acc in enumerate(sorted({r["accuracy"] for r in rows})):
        group = [r for r in rows if r["accuracy"] == acc]
        ks = sorted({r["labels"] for r in group})
        mean = [np.mean([r["spl"] for r in group if r["labels"] == k]) for k in ks]
        by_k.plot(ks, mean, "o-", color=f"C{i}", label=f"C = {acc}")
        by_bits.scatter([r["labels"] * bits_per_label(acc) for r in group], [r["spl"] for r in group],
                        color=f"C{i}", s=14, label=f"C = {acc}")
    by_k.set(xscale="log", xlabel="label budget K", ylabel="pi_HF SPL (greedy, mean over seeds)", ylim=(-0.02, 1.02))
    by_bits.set(xscale="log", xlabel="bits the labels can carry, K (1 - H2(C))", ylabel="pi_HF SPL (each run)",
                ylim=(-0.02, 1.02))
    for ax in (by_k, by_bits):
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_csv(rows, path):
    keys = [k for k in rows[0] if k != "curve"]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in keys})


def markdown(summary, command, machine_s) -> str:
    header = ["C", "K", "variant", "seeds", "pi_HF SPL", "seeds with SPL > 0", "pi_HF goal rate (acting)",
              "labels right", "B_PB accuracy", "queries", "of them for a revisit", "steps", "episodes",
              "queries/step", "human time (s)"]
    body = [[e["accuracy"], e["labels"], e["variant"].replace("_", " "), e["seeds"], pm(e, "spl"),
             e["success_seeds"], pm(e, "goal_rate"), pm(e, "label_accuracy"), pm(e, "purified_accuracy"),
             f"{e['queries']:.0f}", f"{e['revisit_queries']:.0f}", f"{e['steps']:.0f}", f"{e['episodes']:.0f}",
             f"{e['queries_per_step']:.3f}", f"{e['human_time_s']:.0f}"]
            for e in summary]
    return md_report(command, machine_s, header, body)


def grid_table(rows):
    """Mean figures of every (C, eps_AQ, eps_PB) and the pair chosen for each C."""
    summary, best = [], {}
    for acc in sorted({r["accuracy"] for r in rows}):
        pairs = sorted({(r["eps_aq"], r["eps_pb"]) for r in rows if r["accuracy"] == acc})
        mine = []
        for a, b in pairs:
            group = [r for r in rows if (r["accuracy"], r["eps_aq"], r["eps_pb"]) == (acc, a, b)]
            mine.append({"accuracy": acc, "labels": group[0]["labels"], "eps_aq": a, "eps_pb": b,
                         "success_seeds": sum(r["spl"] > 0 for r in group),
                         **group_stats(group, ("spl", "goal_rate", "purified_accuracy", "purified_size",
                                               "queries_per_step"))})
        summary += mine
        # an empty B_PB (NaN accuracy) ranks last
        pick = max(mine, key=lambda e: (e["spl"], e["goal_rate"], np.nan_to_num(e["purified_accuracy"], nan=-1.0),
                                        -e["eps_aq"]))
        best[acc] = (pick["eps_aq"], pick["eps_pb"])
    return summary, best


def grid_markdown(summary, best, command, machine_s) -> str:
    header = ["C", "K", "eps_AQ", "eps_PB", "seeds", "pi_HF SPL", "seeds with SPL > 0", "goal rate (acting)",
              "B_PB accuracy", "B_PB size", "queries/step", "chosen"]
    body = [[e["accuracy"], e["labels"], e["eps_aq"], e["eps_pb"], e["seeds"], f"{e['spl']:.3f}", e["success_seeds"],
             f"{e['goal_rate']:.3f}", f"{e['purified_accuracy']:.3f}", f"{e['purified_size']:.0f}",
             f"{e['queries_per_step']:.3f}", "yes" if best[e["accuracy"]] == (e["eps_aq"], e["eps_pb"]) else ""]
            for e in summary]
    return md_report(command, machine_s, header, body)


def parse_settings(p: argparse.ArgumentParser, values: list) -> dict:
    """--setting C:K options as {accuracy C: label budget K}; a malformed one is a usage error."""
    chosen = {}
    for value in values:
        try:
            c, k = value.split(":")
            chosen[float(c)] = int(k)
        except ValueError:
            p.error(f"--setting {value}: expected C:K, as 0.7:300")
        if not 0.0 <= float(c) <= 1.0 or int(k) < 1:
            p.error(f"--setting {value}: C must be in [0, 1] and K >= 1")
    return chosen


def refuse_bad_options(p: argparse.ArgumentParser, args, eps_aq: float, eps_pb: float) -> None:
    """Every bad option is a usage error here, before any job starts (not a traceback in a worker)."""
    from bci_learning.gating import GateConfig
    from bci_learning.hf_config import HFConfig
    changed = given(p, args)
    if unread := [name for name in vars(args) if name in changed and name not in READS[args.what]
                  and any(name in options for options in READS.values())]:
        settable = {"accuracy", "labels"} & set(unread) and "setting" in READS[args.what]
        hint = ("; give --setting C:K instead" if settable else
                "; it prints its figures and writes no file" if "out" in unread else "")
        p.error(f"{', '.join('--' + n.replace('_', '-') for n in unread)}: not read by {args.what}{hint}")
    for flag, value, least in (("--seeds", args.seeds, 1), ("--first-seed", args.first_seed, 0),
                               ("--workers", args.workers, 1), ("--rl-steps", args.rl_steps, 1),
                               ("--labels", args.labels, 1), ("--folds", args.folds, 2),
                               ("--updates-per-label", args.updates_per_label, 1)):
        if value is not None and value < least:
            p.error(f"{flag} {value}: must be >= {least}")
    if not 0.0 <= args.accuracy <= 1.0:
        p.error(f"--accuracy {args.accuracy:g}: must be in [0, 1]")
    try:
        GateConfig(eps_aq=eps_aq, human_pace_s=args.human_pace).validate()
        HFConfig(eps_pb=eps_pb).validate()
    except ValueError as err:
        p.error(str(err))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("what", choices=list(READS), help="the experiment (above)")
    p.add_argument("--folds", type=int, default=3,
                   help=f"{readers('folds')}: cross-validation folds of the calibration")
    p.add_argument("--task", default="reaching", choices=sorted(SETTINGS),
                   help=f"{readers('task')}: the task")
    p.add_argument("--urdf", default="", help=f"{readers('urdf')}: the robot, as launch.py --urdf takes it "
                                              "(default: the task's own); its results go to files named after it")
    p.add_argument("--rl-steps", type=int, default=None,
                   help=f"{readers('rl_steps')}: t_RL of every run (default: 100000 reaching, 60000 navigation)")
    p.add_argument("--accuracy", type=finite_float, default=0.7, help=f"{readers('accuracy')}: oracle accuracy")
    p.add_argument("--labels", type=int, default=300, help=f"{readers('labels')}: label budget")
    p.add_argument("--variant", choices=VARIANTS, default="full", help=f"{readers('variant')}: which variant")
    p.add_argument("--quick", action="store_true", help=f"{readers('quick')}: 2 seeds, 30 labels: checks that it runs")
    p.add_argument("--seeds", type=int, default=None,
                   help=f"{readers('seeds')}: how many (default: 3 for grid, 10 for the others)")
    p.add_argument("--first-seed", type=int, default=0,
                   help=f"{readers('first_seed')}: run seeds first-seed .. first-seed + seeds - 1")
    p.add_argument("--setting", action="append", metavar="C:K",
                   help=f"{readers('setting')}: run accuracy C with K labels instead of the paper's 0.6:1000 and "
                        "0.7:300 (repeatable; use --out elsewhere to keep docs/RESULTS.md)")
    p.add_argument("--method", action="append", choices=sorted(set(sum(RL_METHODS.values(), ()))),
                   help=f"{readers('method')}: run only this line (repeatable; default: all of the task's)")
    p.add_argument("--eps-aq", type=finite_float, default=None,
                   help=f"{readers('eps_aq')}: active query threshold (default: the GateConfig default)")
    p.add_argument("--eps-pb", type=finite_float, default=None,
                   help=f"{readers('eps_pb')}: purified buffer threshold (default: the HFConfig default)")
    p.add_argument("--human-pace", type=finite_float, default=1.0,
                   help=f"{readers('human_pace')}: seconds a queried action takes: the table's human time "
                        "(queries x this)")
    p.add_argument("--updates-per-label", type=int, default=None,
                   help=f"{readers('updates_per_label')}: F-hat updates after each label (default: the HFConfig "
                        "default)")
    p.add_argument("--sil-updates", type=int, default=None, help=f"{readers('sil_updates')}: imitation minibatches per PPO update "
                                                                 "(default: the PPOConfig default)")
    p.add_argument("--ppo-lr", type=finite_float, default=None,
                   help=f"{readers('ppo_lr')}: PPO learning rate (default: PPOConfig's)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="processes running the jobs; 1: this one")
    p.add_argument("--fresh", action="store_true",
                   help="run every job again, not taking finished ones from the cache (BCI_CACHE_DIR/experiments)")
    p.add_argument("--out", default=str(ROOT / "docs"),
                   help=f"{readers('out')}: where RESULTS.md and results/ (CSV, PNG) are written")
    p.add_argument("--json", action="store_true", help="print the table's figures as JSON instead of the table")
    args = p.parse_args()
    CACHE.fresh = args.fresh
    from bci_learning.gating import GateConfig
    from bci_learning.hf_config import HFConfig
    eps_aq = GateConfig().eps_aq if args.eps_aq is None else args.eps_aq
    eps_pb = HFConfig().eps_pb if args.eps_pb is None else args.eps_pb
    refuse_bad_options(p, args, eps_aq, eps_pb)
    from bci_learning.akinola2019 import BaselineConfig
    import pybullet
    from bci_sim.tasks import make_env, task_config
    if args.urdf == task_config(args.task).urdf:
        args.urdf = ""  # the task's own robot, named: the default's files
    try:
        env = make_env(args.task, urdf=args.urdf)
    except (pybullet.error, OSError, ValueError) as err:
        p.error(f"--urdf {args.urdf}: the {args.task} task cannot be built with it: {err}")
    n_seeds = 2 if args.quick else args.seeds or (3 if args.what == "grid" else 10)
    seeds = range(args.first_seed, args.first_seed + n_seeds)
    chosen = parse_settings(p, args.setting) if args.setting else SETTINGS[args.task]
    starts = f"all {len(env.starts)} start states"
    where = args.task + (f" with {args.urdf}" if args.urdf else "")  # of the RESULTS.md headings
    settings = {acc: 30 for acc in chosen} if args.quick else chosen
    out = pathlib.Path(args.out)
    if "out" in READS[args.what]:
        output_folder(p, "--out", out / "results")
    command = "python scripts/experiment.py " + " ".join(sys.argv[1:])
    t0 = time.time()

    def stage2_job(accuracy, labels, variant, seed, **overrides) -> dict:
        """One stage-2 run (configs' arguments) with this command's options."""
        return dict(dict(accuracy=accuracy, labels=labels, variant=variant, seed=seed, eps_aq=eps_aq, eps_pb=eps_pb,
                         human_pace_s=args.human_pace, task=args.task, urdf=args.urdf,
                         updates_per_label=args.updates_per_label),
                    **overrides)

    if args.what == "capacity":
        print(to_json(capacity(args.urdf), indent=2))
        return 0
    if args.what == "ceiling":  # no runs: the optimum of eq. 4's expectation per (s, a)
        from bci_learning.edl import noisy_label_optimum
        from bci_learning.gating import unsure
        from bci_learning.hf_learning import purified
        rows = [dict(zip(("accuracy", "lam", "p_good", "confidence"), (acc, lam, *noisy_label_optimum(acc, lam))))
                for acc in (0.9, 0.8, 0.7, 0.6) for lam in (1.0, 0.3, 0.1)]
        for r in rows:
            r.update(stops_asking=not unsure(r["confidence"], eps_aq),
                     enters_purified_buffer=purified(True, r["confidence"], eps_pb))
        print(to_json({"eps_aq": eps_aq, "eps_pb": eps_pb, "rows": rows}, indent=2))
        return 0
    if args.what == "offline":
        from bci_eeg.oracle import bits_per_label
        jobs = [{"labels": args.labels, "accuracy": args.accuracy, "seed": s, "urdf": args.urdf} for s in seeds]
        rows = run_all(jobs, args.workers, offline_run)
        summary = {"labels": args.labels, "accuracy": args.accuracy, "bits": args.labels * bits_per_label(args.accuracy),
                   **group_stats(rows, ("greedy_optimal_on_paths", "spl")), "runs": rows}
        print(to_json(summary, indent=2))
        return 0
    if args.what == "random":  # how often exploration alone finds the goal: what RL sparse starts from
        from bci_learning.driver import behaviour_goal_rate
        from bci_learning.policies import UniformPolicy
        episodes = 20 * len(seeds) * 100
        rate = behaviour_goal_rate(env, UniformPolicy(len(env.observation_bounds()[0]), env.action_space.n), 0, episodes)
        print(to_json({"task": args.task, "urdf": env.config.urdf, "episodes": episodes,
                       "uniform_policy_goal_rate": rate}))
        return 0
    if args.what == "coverage":
        rows = run_all([stage2_job(args.accuracy, args.labels, args.variant, s) for s in seeds], args.workers,
                       coverage_run)
        print(to_json(coverage_summary(rows), indent=2))
        return 0
    if args.what == "hf":
        jobs = [stage2_job(acc, k, v, s) for acc, k in settings.items() for v in VARIANTS for s in seeds]
        rows = run_all(jobs, args.workers)
        summary = table(rows)
        name = result_name("hf", args.task, args.urdf)
        publish(out, name, args.quick, rows, markdown(summary, command, time.time() - t0),
                summary if args.json else None, lambda text: (
                    f"## pi_HF on {where}: active query and purified buffer (stage 2)\n\n"
                    f"![SPL vs labels](results/{name}.png)\n\n"
                    f"{text}\nSPL of greedy pi_HF over {starts} after the last label (mean ± std over "
                    f"seeds); goal rate: the fraction of 100 episodes in which pi_HF, sampling its actions as "
                    f"it does in RL's guided steps, reaches the goal; labels right: the share of the labels applied "
                    f"that the oracle's ground truth agrees with (the feedback's realised accuracy, against C); "
                    f"B_PB accuracy against the same ground truth; of them for a revisit: queries asked only "
                    f"because the episode had been in the state before (c_t >= eps_AQ; gating.py); episodes: "
                    f"begun in stage 2; human time = queries x "
                    f"{args.human_pace:g} s. eps_AQ = {eps_aq}, eps_PB = {eps_pb}. A run that stops asking before "
                    f"K labels (pi_HF confident everywhere it goes) ends at the guard of 50 x K steps, so "
                    f"its queries are below K. Per-run figures: [results/{name}.csv](results/{name}.csv).\n"), plot)
        return 0
    if args.what == "budget":  # how many labels at which accuracy pi_HF needs: the full method over a grid
        grid = BUDGET_QUICK if args.quick else BUDGET_GRID
        jobs = [stage2_job(acc, k, "full", s) for acc in grid["accuracies"] for k in grid["labels"] for s in seeds]
        rows = run_all(sorted(jobs, key=lambda j: -j["labels"]), args.workers)  # longest first: both workers busy
        summary = budget_table(rows)
        name = result_name("budget", args.task, args.urdf)
        publish(out, name, args.quick, rows, budget_markdown(summary, command, time.time() - t0),
                summary if args.json else None, lambda text: (
                    f"## pi_HF on {where}: how many labels at which accuracy (stage 2)\n\n"
                    f"![SPL vs labels and bits](results/{name}.png)\n\n{text}\nThe full method (active query, "
                    f"purified buffer, eps_AQ = {eps_aq}, eps_PB = {eps_pb}) at each accuracy C and label budget K; "
                    f"SPL of greedy pi_HF over {starts} after the last label (mean ± std over seeds). A label "
                    f"right with probability C tells at most 1 - H2(C) bits about the truth it judges (the "
                    f"capacity of a binary symmetric channel: 0.119 bits at C = 0.7, 0.029 at 0.6), so K labels "
                    f"carry at most K (1 - H2(C)) bits to any learner. A run whose steps are 50 x K stopped "
                    f"asking before K labels (pi_HF confident wherever it goes) and ended at that guard. Per-run figures: "
                    f"[results/{name}.csv](results/{name}.csv).\n"), budget_plot)
        return 0
    if args.what == "subjects":
        from bci_eeg.subjects import SUBJECTS
        quick = dict(sessions=3, labels=10, rl_steps=1024, folds=2) if args.quick else \
            dict(sessions=20, labels=300, rl_steps=args.rl_steps or RL_STEPS["reaching"], folds=args.folds)
        names = ["S1", "S6"] if args.quick else sorted(SUBJECTS)
        jobs = [dict(subject=n, seed=0, eps_aq=eps_aq, eps_pb=eps_pb, **quick) for n in names]
        rows = run_all(jobs, args.workers, subject_run)
        publish(out, "subjects", args.quick, rows, subjects_markdown(rows, command, time.time() - t0),
                rows if args.json else None, lambda text: (
                    f"## The EEG path per simulated subject (stage 1 -> 3)\n\n{text}\nEach subject: "
                    f"{quick['sessions']} one-minute calibration sessions watching a random policy (about 30 actions "
                    f"each), {quick['folds']}-fold cross-validation of both decoders on the same splits, the better "
                    f"one trained on all epochs; then {quick['labels']} labels decoded online from the subject's "
                    f"simulated EEG (the eeg_decoder's code, in one process) for pi_HF, and {quick['rl_steps']} RL "
                    f"steps guided by it. The paper's six real subjects decoded at 0.51-0.73; 4 of 6 succeeded.\n"))
        return 0
    if args.what == "paper":
        rl_steps = 2048 if args.quick else (args.rl_steps or RL_STEPS[args.task])
        ppo = {k: v for k, v in (("sil_updates", args.sil_updates), ("learning_rate", args.ppo_lr)) if v is not None}
        common = dict(task=args.task, urdf=args.urdf, eps_aq=eps_aq, eps_pb=eps_pb, rl_steps=rl_steps,
                      eval_every=max(rl_steps // 20, 512), ppo=ppo)
        methods = [m for m in RL_METHODS[args.task] if not args.method or m in args.method]
        jobs = [dict(method=m, accuracy=acc, labels=k, seed=s, **common)
                for acc, k in settings.items() for m in methods if m not in RL_BASELINES for s in seeds]
        jobs += [dict(method=m, accuracy=None, labels=0, seed=s, **common)
                 for m in methods if m in RL_BASELINES for s in seeds]
        rows = run_all(jobs, args.workers, paper_run)
        summary = paper_table(rows)
        name = result_name("paper", args.task, args.urdf)
        publish(out, name, args.quick, rows, paper_markdown(summary, command, time.time() - t0),
                summary if args.json else None, lambda text: (
                    f"## {where.capitalize()}: Active HF+RL against the baselines (stage 3)\n\n![SPL vs RL steps]"
                    f"(results/{name}.png)\n\n{text}\nSPL of greedy pi_RL over {starts} after t_RL steps "
                    f"(mean ± std over seeds; the plot shows mean ± std/3 and pi_HF's mean SPL as dashed lines). "
                    f"pi_HF acts for the first 20% of t_RL; RL sparse and RL rich keep the self-imitation buffer too "
                    f"(paper). akinola2019: the baseline of Akinola et al. 2019 (every step judged while its feedback "
                    f"policy has a weight, {BaselineConfig().feedback_steps} steps; no active query, no purified buffer, no "
                    f"self-imitation; bci_learning/akinola2019.py). eps_AQ = {eps_aq}, eps_PB = {eps_pb}. "
                    f"Per-run figures: [results/{name}.csv](results/{name}.csv).\n"), paper_plot)
        return 0
    # grid: eps_AQ x eps_PB for the full method (3 seeds unless --seeds)
    eps = EPS_QUICK if args.quick else EPS_GRID
    grid = [(a, b) for a in eps["eps_aq"] for b in eps["eps_pb"]]
    jobs = [stage2_job(acc, k, "full", s, eps_aq=a, eps_pb=b) for acc, k in settings.items() for a, b in grid
            for s in seeds]
    rows = run_all(jobs, args.workers)
    summary, best = grid_table(rows)
    for acc, (a, b) in best.items():
        print(f"accuracy {acc}: best eps_AQ, eps_PB = {a}, {b}", file=sys.stderr)  # stdout: the table or --json
    name = result_name("grid", args.task, args.urdf)
    publish(out, name, args.quick, rows, grid_markdown(summary, best, command, time.time() - t0),
            {str(k): v for k, v in best.items()} if args.json else None, lambda text: (
                f"## pi_HF on {where}: the eps_AQ x eps_PB grid search (stage 2)\n\n{text}\n"
                f"The full method at each pair, mean over seeds. Chosen per accuracy: the highest greedy SPL; "
                f"where SPL ties, the acting goal rate (what RL's guided steps need), then B_PB accuracy, then "
                f"the lower eps_AQ (fewer queries). Per-run figures: [results/{name}.csv](results/{name}.csv).\n"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
