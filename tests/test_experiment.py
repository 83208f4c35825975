import csv
import json
import subprocess
import sys

from test_graph import ROOT


def test_quick_hf_experiment_writes_its_artefacts(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "experiment.py"), "hf", "--quick", "--json",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout[p.stdout.index("["):])
    assert {(e["accuracy"], e["variant"]) for e in summary} == {
        (a, v) for a in (0.6, 0.7) for v in ("full", "no_aq", "no_pb")}
    assert all(e["queries"] == 30 for e in summary)           # the label budget, used up exactly
    assert all(e["queries_per_step"] == 1.0 for e in summary if e["variant"] == "no_aq")
    rows = list(csv.DictReader(open(tmp_path / "results" / "hf_quick.csv")))
    assert len(rows) == 12
    assert (tmp_path / "results" / "hf_quick.png").stat().st_size > 10_000


def test_quick_paper_experiment_writes_its_artefacts(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "experiment.py"), "paper", "--quick", "--json",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout[p.stdout.index("["):])
    assert {e["method"] for e in summary} == {"active_hf_rl", "no_aq", "no_pb", "rl_sparse", "rl_rich"}
    assert all(e["seeds"] == 2 and e["rl_steps"] == 2048 for e in summary)
    rows = list(csv.DictReader(open(tmp_path / "results" / "paper_quick.csv")))
    assert len(rows) == 16 and all(int(r["rl_steps_used"]) >= 2048 for r in rows)
    assert (tmp_path / "results" / "paper_quick.png").stat().st_size > 10_000
    assert not (tmp_path / "RESULTS.md").exists()  # a quick run never overwrites the reported figures
