import csv
import json
import os
import subprocess
import sys

import pytest
from graph_run import ROOT


def test_quick_hf_experiment_writes_its_artefacts(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "experiment.py"), "hf", "--quick", "--json",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert {(e["accuracy"], e["variant"]) for e in summary} == {
        (a, v) for a in (0.6, 0.7) for v in ("full", "no_aq", "no_pb")}
    assert all(e["queries"] == 30 for e in summary)           # the label budget, used up exactly
    assert all(e["queries_per_step"] == 1.0 for e in summary if e["variant"] == "no_aq")
    rows = list(csv.DictReader(open(tmp_path / "results" / "hf_quick.csv")))
    assert len(rows) == 12
    # every step asks without active query, so none is asked for a revisit alone
    assert all(int(r["revisit_queries"]) == 0 for r in rows if r["variant"] == "no_aq")
    assert all(0 <= int(r["revisit_queries"]) <= int(r["queries"]) and int(r["episodes"]) >= 1 for r in rows)
    right = [float(r["label_accuracy"]) * int(r["labels_used"]) for r in rows]  # labels the truth agrees with
    assert all(abs(n - round(n)) < 1e-6 and 0 <= n <= 30 for n in right)
    assert (tmp_path / "results" / "hf_quick.png").stat().st_size > 10_000


def test_quick_budget_experiment_reports_the_bits_the_labels_carry(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "experiment.py"), "budget", "--quick", "--json",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert [(e["accuracy"], e["labels"]) for e in summary] == [(0.7, 20), (0.7, 40), (1.0, 20), (1.0, 40)]
    bits = {(e["accuracy"], e["labels"]): e["bits"] for e in summary}
    assert bits[(1.0, 40)] == 40 and abs(bits[(0.7, 40)] - 40 * 0.1187) < 0.01
    assert all(e["seeds"] == 2 for e in summary)
    rows = list(csv.DictReader(open(tmp_path / "results" / "budget_quick.csv")))
    assert len(rows) == 8 and all(int(r["labels_used"]) == int(r["labels"]) for r in rows)
    assert (tmp_path / "results" / "budget_quick.png").stat().st_size > 10_000
    assert not (tmp_path / "RESULTS.md").exists()


def test_quick_paper_experiment_writes_its_artefacts(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "experiment.py"), "paper", "--quick", "--json",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert {e["method"] for e in summary} == {"active_hf_rl", "no_aq", "no_pb", "akinola2019", "rl_sparse", "rl_rich"}
    assert all(e["seeds"] == 2 and e["rl_steps"] == 2048 for e in summary)
    rows = list(csv.DictReader(open(tmp_path / "results" / "paper_quick.csv")))
    assert len(rows) == 20 and all(int(r["rl_steps_used"]) >= 2048 for r in rows)
    guided = [r for r in rows if r["method"] in ("active_hf_rl", "no_aq", "no_pb")]  # the rows with a pi_HF
    assert all(0 <= float(r["label_accuracy"]) <= 1 for r in guided)
    assert all(r["label_accuracy"] == "nan" for r in rows if r not in guided)
    assert (tmp_path / "results" / "paper_quick.png").stat().st_size > 10_000
    assert not (tmp_path / "RESULTS.md").exists()  # a quick run never overwrites the reported figures


def test_quick_navigation_paper_experiment_has_the_akinola_baseline(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "experiment.py"), "paper", "--task", "navigation",
                        "--quick", "--json", "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert {(e["method"], e["accuracy"]) for e in summary} == {
        ("active_hf_rl", 0.6), ("active_hf_rl", 0.7), ("akinola2019", 0.6), ("akinola2019", 0.7),
        ("rl_sparse", None), ("rl_rich", None)}
    baseline = [e for e in summary if e["method"] == "akinola2019"]
    assert all(e["labels"] >= 2048 for e in baseline)  # every step it took was judged (2048 < its feedback phase)
    rows = list(csv.DictReader(open(tmp_path / "results" / "paper_navigation_quick.csv")))
    assert len(rows) == 12 and {r["task"] for r in rows} == {"navigation"}
    assert (tmp_path / "results" / "paper_navigation_quick.png").stat().st_size > 10_000


def test_paper_experiment_runs_only_the_lines_asked_for(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "experiment.py"), "paper", "--quick", "--json",
                        "--setting", "0.8:20", "--method", "no_aq", "--method", "rl_rich", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert {(e["method"], e["accuracy"]) for e in summary} == {("no_aq", 0.8), ("rl_rich", None)}
    rows = list(csv.DictReader(open(tmp_path / "results" / "paper_quick.csv")))
    assert len(rows) == 4


def test_quick_subjects_experiment_runs_the_eeg_path_end_to_end(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "experiment.py"), "subjects", "--quick", "--json",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    rows = json.loads(p.stdout)
    assert [r["subject"] for r in rows] == ["S1", "S6"]
    for r in rows:
        assert r["decoder"] in ("eegnet", "xdawn") and 0 <= r["online_label_accuracy"] <= 1
    # the easy subject's decoded labels beat the hopeless one's
    assert rows[0]["xdawn_ts_lr_roc_auc"] > rows[1]["xdawn_ts_lr_roc_auc"]


@pytest.mark.parametrize("robot, free_states", [([], 4215), (["--urdf", "franka_panda/panda.urdf"], 4422)])
def test_f_hat_can_represent_the_reaching_policy(robot, free_states):
    """Trained on the ground truth of every state, F-hat's greedy policy solves the task: what
    limits pi_HF is the feedback, not the network (experiment.py capacity), on either robot's table."""
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "experiment.py"), "capacity", *robot],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    result = json.loads(p.stdout)
    assert result["free_states"] == free_states and result["greedy_optimal"] > 0.97 and result["spl"] > 0.9


def test_ceiling_says_where_mixed_labels_keep_f_hat_below_the_thresholds():
    """experiment.py ceiling: at lambda = 1 and accuracy 0.7 F-hat stays below the paper's
    eps_AQ = 0.5 wherever its labels are mixed, so active query cannot stop asking there."""
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "experiment.py"), "ceiling", "--eps-aq", "0.5",
                        "--eps-pb", "0.6"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    result = json.loads(p.stdout)
    rows = {(r["accuracy"], r["lam"]): r for r in result["rows"]}
    assert result["eps_aq"] == 0.5 and not rows[0.7, 1.0]["stops_asking"] and rows[0.9, 1.0]["stops_asking"]
    assert rows[0.7, 0.1]["enters_purified_buffer"] and not rows[0.7, 1.0]["enters_purified_buffer"]


def test_offline_f_hat_needs_more_labels_than_a_few_to_get_every_path_state_right():
    """experiment.py offline: F-hat fitted to random perfect labels on the shortest paths; 30
    leave states wrong (listed), 3000 solve the task."""
    result = {}
    for labels in (30, 3000):
        p = subprocess.run([sys.executable, str(ROOT / "scripts" / "experiment.py"), "offline", "--labels", str(labels),
                            "--accuracy", "1.0", "--seeds", "1", "--workers", "1"], capture_output=True, text=True,
                           timeout=300)
        assert p.returncode == 0, p.stderr
        result[labels] = json.loads(p.stdout)
    few, many = result[30]["runs"][0], result[3000]["runs"][0]
    assert few["greedy_optimal_on_paths"] < many["greedy_optimal_on_paths"] == 1.0 and many["spl"] > 0.9
    assert len(few["wrong"]) == round((1 - few["greedy_optimal_on_paths"]) * few["path_states"]) > 0


def test_random_exploration_finds_the_navigation_goal_but_not_the_reaching_one(tmp_path):
    """Reaching runs on an empty table cache: building its table makes pybullet connect and
    print ("argv[0]="), and that must not reach the JSON on stdout."""
    rates = {}
    for task, cache in (("navigation", {}), ("reaching", {"BCI_CACHE_DIR": str(tmp_path)})):
        p = subprocess.run([sys.executable, str(ROOT / "scripts" / "experiment.py"), "random", "--task", task,
                            "--seeds", "1"], capture_output=True, text=True, timeout=300, env={**os.environ, **cache})
        assert p.returncode == 0, p.stderr
        result = json.loads(p.stdout)
        assert result["task"] == task and result["episodes"] == 2000
        rates[task] = result["uniform_policy_goal_rate"]
    assert rates["reaching"] == 0.0 < rates["navigation"] < 0.01
    assert list(tmp_path.glob("reaching-*.npz")), "the table was not built in the empty cache"


def test_an_experiment_on_another_robot_writes_files_and_a_section_of_its_own(tmp_path):
    (tmp_path / "RESULTS.md").write_text("# Results\n\n<!-- hf -->\nthe xArm's section\n<!-- /hf -->\n")
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "experiment.py"), "hf", "--setting", "1.0:5",
                        "--seeds", "1", "--urdf", "franka_panda/panda.urdf", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    rows = list(csv.DictReader(open(tmp_path / "results" / "hf_franka_panda_panda.csv")))
    assert len(rows) == 3 and {r["urdf"] for r in rows} == {"franka_panda/panda.urdf"}
    results = (tmp_path / "RESULTS.md").read_text()
    assert "the xArm's section" in results and "<!-- hf_franka_panda_panda -->" in results
    assert "## pi_HF on reaching with franka_panda/panda.urdf: active query" in results
    assert not (tmp_path / "results" / "hf.csv").exists()


def test_quick_grid_search_reports_every_pair_and_one_choice_per_accuracy(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "experiment.py"), "grid", "--quick", "--json",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    best = json.loads(p.stdout)
    assert set(best) == {"0.6", "0.7"} and all(pair in ([0.3, 0.5], [0.5, 0.5]) for pair in best.values())
    rows = list(csv.DictReader(open(tmp_path / "results" / "grid_quick.csv")))
    assert len(rows) == 2 * 2 * 2  # accuracies x pairs x seeds
    assert not (tmp_path / "RESULTS.md").exists()


def test_coverage_puts_every_label_in_one_band_of_steps_to_the_goal():
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "experiment.py"), "coverage", "--accuracy", "1.0",
                        "--labels", "30", "--seeds", "2"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert summary["seeds"] == 2 and list(summary["by_steps_to_goal"]) == ["0-10", "11-21", "22-32", "33+"]
    for run in summary["runs"]:
        assert run["labels_used"] == 30
        assert sum(b["labels"] for b in run["by_steps_to_goal"].values()) == 30
    assert abs(sum(b["label_fraction"] for b in summary["by_steps_to_goal"].values()) - 1.0) < 1e-9
    assert all(0.0 <= b[key] <= 1.0 for b in summary["by_steps_to_goal"].values()
               for key in ("greedy_right_on_paths", "sure_wrong_on_paths"))


def test_bad_options_are_refused_before_any_job_starts(tmp_path):
    """One usage error naming the option, not a traceback from a worker (and --seeds 0 is not "the default")."""
    for bad, named in ((["hf", "--seeds", "0"], "--seeds 0: must be >= 1"),
                       (["hf", "--setting", "0.7"], "--setting 0.7: expected C:K"),
                       (["paper", "--setting", "1.5:300"], "--setting 1.5:300: C must be in [0, 1]"),
                       (["hf", "--eps-aq", "2"], "eps_aq must be in [0, 1]"),
                       # an option the experiment does not read is refused, not ignored
                       (["hf", "--accuracy", "0.8", "--labels", "1000"],
                        "--accuracy, --labels: not read by hf; give --setting C:K instead"),
                       (["paper", "--updates-per-label", "3", "--human-pace", "2"],
                        "--human-pace, --updates-per-label: not read by paper"),
                       (["coverage", "--labels", "30"],  # every case here gives --out
                        "--out: not read by coverage; it prints its figures and writes no file"),
                       (["ceiling", "--urdf", "franka_panda/panda.urdf"], "--urdf, --out: not read by ceiling"),
                       (["hf", "--urdf", "nosuch/robot.urdf"],
                        "--urdf nosuch/robot.urdf: the reaching task cannot be built with it")):
        p = subprocess.run([sys.executable, str(ROOT / "scripts" / "experiment.py"), *bad, "--out", str(tmp_path)],
                           capture_output=True, text=True, timeout=120)
        assert p.returncode == 2 and named in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert not list(tmp_path.iterdir())


def test_a_stopped_sweep_run_again_goes_on_from_the_runs_it_had_not_finished(tmp_path):
    """Each finished run's row is kept as it comes (BCI_CACHE_DIR/experiments): the same command
    again runs only the rest, and a row is the same whether it was run now or before."""
    env = {**os.environ, "BCI_CACHE_DIR": str(tmp_path / "cache")}

    def sweep(out, *options):
        p = subprocess.run([sys.executable, str(ROOT / "scripts" / "experiment.py"), "hf", "--quick", "--out",
                            str(tmp_path / out), *options], capture_output=True, text=True, timeout=600, env=env)
        assert p.returncode == 0, p.stderr
        rows = list(csv.DictReader(open(tmp_path / out / "results" / "hf_quick.csv")))
        return p.stderr, [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # all but the compute time

    said, first = sweep("first")
    assert "from the cache" not in said and len(first) == 12
    kept = sorted((tmp_path / "cache" / "experiments").glob("one_run-*.json"))
    assert len(kept) == 12
    for path in kept[:5]:  # as if the sweep had been stopped before these
        path.unlink()
    said, again = sweep("again")
    assert "7 of 12 runs from the cache" in said and again == first
    said, fresh = sweep("fresh", "--setting", "0.7:30", "--fresh", "--workers", "1")
    assert "from the cache" not in said and fresh == [r for r in first if r["accuracy"] == "0.7"]
