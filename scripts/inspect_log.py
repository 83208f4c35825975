#!/usr/bin/env python3
"""Summarise, plot and compare runs from their MCAP logs (no ROS environment needed).

    python scripts/inspect_log.py runs/<id>                 # a table of everything in the log
    python scripts/inspect_log.py runs/<id> --plot run.png  # SPL, label and purified-buffer accuracy
    python scripts/inspect_log.py runs/<id> --view view.png # the robot's path among the scene boxes, the queries
    python scripts/inspect_log.py runs/<id> --csv out/      # the curves as CSV
    python scripts/inspect_log.py runs/<id> --json          # the summary as JSON
    python scripts/inspect_log.py compare runs/a runs/b --plot cmp.png
    python scripts/inspect_log.py recover runs/<id>         # a log its recorder did not finish, as a finished bag

RUN is a run directory or a .mcap file. Only the mcap and mcap-ros2-support libraries are
needed: the messages are decoded from the schemas inside the log. Started with another Python,
the script runs itself again with the .venv's, which has them.
"""
import argparse
import csv
import math
import pathlib
import sys

from workspace import HelpFormatter, reenter_venv

reenter_venv()  # before the imports that only the venv has

import numpy as np  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parent.parent
for package in ("bci_learning", "bci_sim"):  # the pure reader and the tasks' action names, not the ROS packages
    sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / package))

from bci_learning.mcap_log import is_finished, left_out, recover  # noqa: E402
from bci_learning.run_summary import (BadConfigError, NotMcapError, SCALARS, fmt, load_run, mcap_path,  # noqa: E402
                                     report, run_config, saved_config, summarize, to_json)

def plot(summaries: dict, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax_spl, ax_pb) = plt.subplots(1, 2, figsize=(11, 4))
    for name, s in summaries.items():
        for policy in ("hf", "rl"):
            pts = [(c["labels"] if policy == "hf" else c["steps"], c["spl"]) for c in s["curves"]["spl"]
                   if c["policy"] == policy]
            if pts:
                ax_spl.plot(*zip(*pts), marker=".", label=f"{name} pi_{policy.upper()}")
        pb = [(c["labels"], c["accuracy"]) for c in s["curves"]["purified"] if c["size"]]
        labelled = [(c["labels"], c["accuracy"]) for c in s["curves"]["label_accuracy"] if math.isfinite(c["accuracy"])]
        color = None  # one colour per run: B_PB solid, every label dashed
        if pb:
            color = ax_pb.plot(*zip(*pb), label=f"{name} B_PB")[0].get_color()
        if labelled:
            ax_pb.plot(*zip(*labelled), linestyle="--", color=color, label=f"{name} every label")
    ax_spl.set(title="greedy SPL over the start set", xlabel="labels (pi_HF) / steps (pi_RL)", ylabel="SPL",
               ylim=(-0.02, 1.02))
    ax_pb.set(title="labels and purified buffer", xlabel="labels", ylabel="accuracy vs ground truth", ylim=(0, 1.02))
    for ax in (ax_spl, ax_pb):
        if ax.get_legend_handles_labels()[0]:
            ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def cuboid_edges(center, size):
    """The 12 edges of an axis-aligned box, as pairs of corners."""
    corners = [[c + d * s / 2 for c, s, d in zip(center, size, signs)]
               for signs in ((-1, -1, -1), (1, -1, -1), (1, 1, -1), (-1, 1, -1),
                             (-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1))]
    pairs = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]
    return [(corners[a], corners[b]) for a, b in pairs]


def hf_path(run) -> tuple:
    """(the task's action names, the robot's positions in each episode, (time, query, the
    position it was asked in or None) for each query), from a run loaded with its state and
    query topics: the arm's end effector or the Husky's base, as State.position gives it."""
    from bci_sim.tasks import task_config
    action_names = task_config(run_config(run).get("sim", {}).get("task", "reaching")).action_names
    episodes, where = {}, {}  # where: (episode, step) -> the position in that state
    for _, st in run.topics.get("state", []):
        episodes.setdefault(st.episode, []).append(tuple(st.position))
        where[st.episode, st.step] = tuple(st.position)
    return action_names, episodes, [(t, q, where.get((q.episode, q.step))) for t, q in run.topics.get("query", [])]


def view(run_path: pathlib.Path, path: str) -> None:
    """What Foxglove's layout shows, as a still: the robot's path in the HF phase among the
    logged scene boxes, each query coloured by its label where it was asked, and the query timeline."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    run = load_run(run_path, topics=("feedback", "scene", "state", "query", "phase"))
    action_names, episodes, queries = hf_path(run)
    labels = {m.query_id: m.label for _, m in run.topics.get("feedback", [])}
    colour = {1: "tab:green", 0: "tab:red", -1: "tab:gray"}
    t0 = run.span_ns[0]
    fig = plt.figure(figsize=(12, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    for _, markers in run.topics.get("scene", [])[-1:]:
        for m in markers.markers:
            p, sc, c = m.pose.position, m.scale, m.color
            for a, b in cuboid_edges((p.x, p.y, p.z), (sc.x, sc.y, sc.z)):
                ax.plot(*zip(a, b), color=(c.r, c.g, c.b), alpha=max(c.a, 0.4), lw=1)
    for points in episodes.values():
        ax.plot(*zip(*points), color="tab:blue", alpha=0.35, lw=0.8)
    placed = [(q, at) for _, q, at in queries if at is not None]
    if placed:
        ax.scatter(*zip(*(at for _, at in placed)), c=[colour[labels.get(q.query_id, -1)] for q, _ in placed], s=8,
                   depthshade=False)
    n_episodes, n_queries = len(episodes), len(queries)
    ax.set(title=f"HF phase: {n_episodes} episode{'s' * (n_episodes != 1)}, {n_queries} "
                 f"quer{'y' if n_queries == 1 else 'ies'}", xlabel="x (m)", ylabel="y (m)", zlabel="z (m)")
    if not any(p[2] for points in episodes.values() for p in points):  # on the floor (the Husky): from above
        ax.view_init(elev=90, azim=-90)
        ax.set(zticks=[], zlabel="")
    else:
        ax.view_init(elev=20, azim=-35)
    ax.set_box_aspect(np.ptp(np.array([ax.get_xlim(), ax.get_ylim(), ax.get_zlim()]), axis=1))
    tl = fig.add_subplot(1, 2, 2)
    for t, q, _ in queries:
        tl.scatter((t - t0) / 1e9, q.action, color=colour[labels.get(q.query_id, -1)], s=10)
    for t, ph in run.topics.get("phase", []):
        tl.axvline((t - t0) / 1e9, color="k", lw=0.8, ls="--")
        tl.annotate(ph.reason or str(ph.phase), ((t - t0) / 1e9, len(action_names) - 0.7), fontsize=7, rotation=90,
                    va="top")
    if queries:  # the HF phase, where the queries are
        tl.set_xlim((queries[0][0] - t0) / 1e9 - 1, (queries[-1][0] - t0) / 1e9 + 1)
    tl.set(title="queries over time (green: good, red: bad, grey: no label)", xlabel="time (s)",
           ylabel="queried action", yticks=range(len(action_names)), yticklabels=action_names,
           ylim=(-0.5, len(action_names) - 0.5))
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def export_csv(s: dict, out: pathlib.Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for name, rows in s["curves"].items():
        with open(out / f"{name}.csv", "w", newline="") as f:
            keys = list(rows[0]) if rows else ["labels"]
            w = csv.DictWriter(f, keys)
            w.writeheader()
            w.writerows(rows)


def recover_run(argv) -> int:
    """What the launcher does to the log of a recorder that did not finish (killed, or out of disk),
    for when it could not: a finished bag with every record flushed, the torn file kept beside it."""
    p = argparse.ArgumentParser(prog="inspect_log.py recover", description=recover_run.__doc__)
    p.add_argument("run", metavar="RUN_DIR", help="a run directory (or its run.mcap)")
    run = pathlib.Path(p.parse_args(argv).run)
    mcap = run if run.name == "run.mcap" else run / "run.mcap"  # the run directory, or its log
    if not mcap.is_file():
        why = f"{run} is not a run's log (run.mcap): give its run directory" if run.is_file() else f"no {mcap}"
        print(f"inspect_log.py recover: error: {why}", file=sys.stderr)
        return 2
    if is_finished(mcap):
        print(f"{mcap} is a finished log: nothing to do")
        return 0
    damaged = []
    try:
        count = recover(mcap.parent, damaged=damaged)
    except OSError as err:
        print(f"inspect_log.py recover: error: {err} ({mcap} is as it was)", file=sys.stderr)
        return 1
    print(f"rewrote the {count} messages of {mcap} as a finished bag (the torn file is kept as run.mcap.killed)"
          f"{left_out(damaged)}")
    return 0


def refuse_bad_outputs(p: argparse.ArgumentParser, args, compare: bool) -> None:
    """Before the log is read, so that a typo costs nothing and nothing asked for is skipped."""
    one_run = [f"--{k}" for k in ("view", "csv") if getattr(args, k)]
    if compare and one_run:
        p.error(f"{', '.join(one_run)}: one run only, not with compare")
    pictures = [(f"--{k}", getattr(args, k)) for k in ("plot", "view") if getattr(args, k)]
    if pictures:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        formats = FigureCanvasAgg.get_supported_filetypes()
        for option, name in pictures:
            if pathlib.Path(name).suffix.lower().lstrip(".") not in formats:
                p.error(f"{option} {name}: the file's suffix names its format, one of .{', .'.join(sorted(formats))}")
    if args.csv and pathlib.Path(args.csv).exists() and not pathlib.Path(args.csv).is_dir():
        p.error(f"--csv {args.csv}: a file; give the folder the CSV files go in")


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "recover":
        return recover_run(argv[1:])
    compare = bool(argv) and argv[0] == "compare"
    p = argparse.ArgumentParser(prog="inspect_log.py" + (" compare" if compare else ""), description=__doc__,
                                formatter_class=HelpFormatter)
    p.add_argument("runs", nargs="+" if compare else 1, metavar="RUN", help="a run directory or a .mcap file")
    p.add_argument("--plot", metavar="FILE.png", help="greedy SPL (pi_HF by labels, pi_RL by steps) and the "
                        "accuracy of the labels and of B_PB, every run in one figure")
    p.add_argument("--view", metavar="FILE.png", help="the robot's path and the queries (one run)")
    p.add_argument("--csv", metavar="DIR", help="the curves as CSV files (one run)")
    p.add_argument("--json", action="store_true", help="the summary as JSON instead of a table")
    args = p.parse_args(argv[1:] if compare else argv)
    refuse_bad_outputs(p, args, compare)
    paths = [pathlib.Path(r).resolve() for r in args.runs]
    logs = [mcap_path(q) for q in paths]
    if len(set(logs)) < len(logs):  # a table of one run beside itself would hide that a column is missing
        twice = sorted({str(q) for q in logs if logs.count(q) > 1})
        print(f"inspect_log.py: error: the same log given twice: {', '.join(twice)}", file=sys.stderr)
        return 2
    try:
        for q in paths:
            if q.is_dir() and not mcap_path(q).exists():  # a folder of runs (runs/) rather than one of them
                inside = sorted(r.name for r in q.iterdir() if (r / "run.mcap").is_file())
                only = saved_config(q).get("run", {}).get("only")  # one machine's part of a run (--only)
                print(f"inspect_log.py: error: {q} is not a run directory (no run.mcap)"
                      + (f"; the runs in it: {', '.join(inside)}" if inside else "")
                      + (f"; it holds the part of a run started with --only {only}: the run's log is on the machine "
                         "that ran its recorder" if only else ""), file=sys.stderr)
                return 2
        if args.view and saved_config(logs[0].parent).get("run", {}).get("hf_phase") is False:
            print(f"inspect_log.py: error: --view draws the HF phase's path and queries, and {paths[0]} ran none "
                  "(--no-hf); its pi_RL acts in `scripts/evaluate.py RUN --gif FILE.gif`", file=sys.stderr)
            return 2
        unique = len({q.name for q in paths}) == len(paths)
        summaries = {(q.name if unique else str(q)): summarize(q) for q in paths}
    except (NotMcapError, BadConfigError, FileNotFoundError, IsADirectoryError) as err:
        print(f"inspect_log.py: error: {err}", file=sys.stderr)
        return 2
    if args.json:
        print(to_json(summaries if compare else next(iter(summaries.values())), indent=2, default=str))
    elif compare:
        names = list(summaries)
        print("| " + " | ".join(["figure", *names]) + " |\n|" + "---|" * (len(names) + 1))
        for k in SCALARS:
            print("| " + " | ".join([k, *(fmt(summaries[n][k]) for n in names)]) + " |")
    else:
        print(report(next(iter(summaries.values()))))
    try:
        for picture in filter(None, (args.plot, args.view)):
            pathlib.Path(picture).parent.mkdir(parents=True, exist_ok=True)
        if args.plot:
            plot(summaries, args.plot)
        if args.view:
            view(paths[0], args.view)
        if args.csv:
            export_csv(next(iter(summaries.values())), pathlib.Path(args.csv))
    except OSError as err:
        print(f"inspect_log.py: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
