#!/usr/bin/env python3
"""Summarise, plot and compare runs from their MCAP logs (no ROS environment needed).

    python scripts/inspect_log.py runs/<id>                 # a table of everything in the log
    python scripts/inspect_log.py runs/<id> --plot run.png  # SPL and purified-buffer curves
    python scripts/inspect_log.py runs/<id> --csv out/      # the curves as CSV
    python scripts/inspect_log.py runs/<id> --json          # the summary as JSON
    python scripts/inspect_log.py compare runs/a runs/b --plot cmp.png

RUN is a run directory or a .mcap file. Only the mcap and mcap-ros2-support libraries are
needed (the .venv has them): the messages are decoded from the schemas inside the log.
"""
import argparse
import csv
import json
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / "bci_learning"))  # the pure reader, not the ROS package

from bci_learning.run_summary import NotMcapError, summarize  # noqa: E402

SCALARS = ("seed", "duration_s", "messages", "steps", "queries", "labels", "label_budget", "timeouts",
           "queries_per_step", "human_time_s", "episodes", "goals", "collisions", "mean_spl", "hf_spl",
           "rl_spl", "purified_size", "purified_accuracy")


def fmt(v) -> str:
    if isinstance(v, float):
        return "-" if v != v else f"{v:.3f}"
    return "-" if v is None else str(v)


def report(s: dict) -> str:
    lines = [f"run: {s['mcap']}" + ("   (TRUNCATED: the recorder did not finish; read what is there)"
                                     if s["truncated"] else "")]
    lines += [f"  {k:<18} {fmt(s[k])}" for k in SCALARS]
    lines.append("phases:")
    lines += [f"  {p['t_s']:8.2f} s  {p['phase']:<8} {p['reason']}" for p in s["phases"]] or ["  -"]
    lines.append("topics:")
    width = max((len(t) for t in s["topics"]), default=5)
    twidth = max((len(v["type"]) for v in s["topics"].values()), default=5)
    lines += [f"  {t:<{width}}  {v['type']:<{twidth}} {v['count']:>7}  {v['rate_hz']:8.1f} Hz"
              for t, v in s["topics"].items()]
    lines.append("node counters (rejected input and other events; zeros left out):")
    lines += [f"  {node}: {c}" for node, c in s["counters"].items() if c] or ["  none"]
    if s["silent_nodes"]:
        lines.append(f"nodes that stopped reporting before the end (died or hung): {', '.join(s['silent_nodes'])}")
    return "\n".join(lines)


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
        if pb:
            ax_pb.plot(*zip(*pb), label=name)
    ax_spl.set(title="greedy SPL over the start set", xlabel="labels (pi_HF) / steps (pi_RL)", ylabel="SPL",
               ylim=(-0.02, 1.02))
    ax_pb.set(title="purified buffer accuracy", xlabel="labels", ylabel="accuracy vs ground truth", ylim=(0, 1.02))
    for ax in (ax_spl, ax_pb):
        if ax.get_legend_handles_labels()[0]:
            ax.legend()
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


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    compare = bool(argv) and argv[0] == "compare"
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+" if compare else 1, metavar="RUN")
    p.add_argument("--plot", metavar="FILE.png")
    p.add_argument("--csv", metavar="DIR")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv[1:] if compare else argv)
    try:
        paths = [pathlib.Path(r).resolve() for r in args.runs]
        unique = len({q.name for q in paths}) == len(paths)
        summaries = {(q.name if unique else str(q)): summarize(q) for q in paths}
    except (NotMcapError, FileNotFoundError, IsADirectoryError) as err:
        print(f"inspect_log.py: error: {err}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summaries if compare else next(iter(summaries.values())), indent=2, default=str))
    elif compare:
        names = list(summaries)
        print("| " + " | ".join(["figure", *names]) + " |\n|" + "---|" * (len(names) + 1))
        for k in SCALARS:
            print("| " + " | ".join([k, *(fmt(summaries[n][k]) for n in names)]) + " |")
    else:
        print(report(next(iter(summaries.values()))))
    if args.plot:
        plot(summaries, args.plot)
    if args.csv and not compare:
        export_csv(next(iter(summaries.values())), pathlib.Path(args.csv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
