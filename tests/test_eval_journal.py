"""`lcb eval` keeps each finished episode as it ends, and `--resume` runs only the rest."""
import json

import pytest
import torch

from lcb_ros.evaluation.evaluate import evaluate
from lcb_ros.evaluation.journal import EpisodeJournal, journal_path
from lcb_ros.evaluation.loop import EvalConfig
from lcb_ros.evaluation.workers import ProgressReport, run_workers
from lcb_ros.policy.configuration_policy import PolicyConfig
from lcb_ros.policy.modeling_policy import PolicyModel


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    root = tmp_path_factory.mktemp("ckpt")
    torch.manual_seed(0)
    PolicyModel(PolicyConfig.tiny(latent_dim=384)).save_pretrained(root / "policy")
    return root


def _short(**kw):
    base = dict(families=("block_to_block", "separate"), episodes=2, max_steps=6, workers=1)
    base.update(kw)
    return EvalConfig(**base)


def test_a_stopped_run_resumed_gives_the_results_of_one_that_was_not(tiny_checkpoint, tmp_path):
    at = journal_path(tmp_path / "results.json")
    assert at.name == "results.json.episodes.jsonl"
    whole = evaluate(_short(), ["oracle-language"], tiny_checkpoint, progress=lambda _: None, journal_at=at)
    lines = at.read_text().splitlines()
    assert json.loads(lines[0])["config"]["max_steps"] == 6 and len(lines) == 1 + 4
    # the stop: two episodes finished, the third cut off while its line was being written
    at.write_text("\n".join(lines[:3]) + "\n" + lines[3][:25])
    said = []
    resumed = evaluate(_short(workers=2), ["oracle-language"], tiny_checkpoint, progress=said.append,
                       journal_at=at, resume=True)
    assert resumed["episodes"] == whole["episodes"]
    assert resumed["oracle-language"]["block_to_block"] == whole["oracle-language"]["block_to_block"]
    assert resumed["oracle-language"]["throughput"]["episodes_kept_from_a_stopped_run"] == 2
    assert "oracle-language: 2 of 4 episodes kept from the stopped run, 2 to run" in said
    assert [m for m in said if " episodes, " in m][-1].startswith("oracle-language: 2/2 episodes")
    rows = [json.loads(x) for x in at.read_text().splitlines()[1:]]   # the workers' rows were kept too
    assert sorted((r["family"], r["seed"]) for r in rows) == sorted(
        (e["family"], e["seed"]) for e in whole["episodes"]["oracle-language"])


def test_a_kept_run_is_never_overwritten_or_mixed_with_other_settings(tmp_path):
    at = tmp_path / "r.json.episodes.jsonl"
    cfg = {"episodes": 2, "max_steps": 6, "workers": 1}
    with pytest.raises(FileNotFoundError, match="no stopped run to continue"):
        EpisodeJournal.open(at, cfg, tmp_path, "abc1234", resume=True)
    EpisodeJournal.open(at, cfg, tmp_path, "abc1234", resume=False).append(
        "lcb", {"family": "separate", "seed": 7, "success": True})
    with pytest.raises(FileExistsError, match="pass --resume to continue it"):
        EpisodeJournal.open(at, cfg, tmp_path, "abc1234", resume=False)
    with pytest.raises(ValueError, match="config.max_steps: 6 then, 200 now"):
        EpisodeJournal.open(at, {**cfg, "max_steps": 200}, tmp_path, "abc1234", resume=True)
    with pytest.raises(ValueError, match="commit: 'abc1234' then, 'def5678' now"):
        EpisodeJournal.open(at, cfg, tmp_path, "def5678", resume=True)
    kept = EpisodeJournal.open(at, {**cfg, "workers": 2}, tmp_path, "abc1234", resume=True)  # workers change nothing
    assert kept.done("lcb") == {("separate", 7): {"family": "separate", "seed": 7, "success": True}}
    assert kept.done("oracle-language") == {}


def test_rows_a_worker_wrote_reach_the_caller_when_another_worker_fails(tmp_path, monkeypatch):
    (tmp_path / "fake_eval_worker.py").write_text(
        "import json, sys, time\n"
        "job = json.load(open(sys.argv[1]))\n"
        "with open(sys.argv[2], 'w') as out:\n"
        "    for k in range(job['rows']):\n"
        "        out.write(json.dumps({'worker': job['id'], 'k': k}) + '\\n'); out.flush()\n"
        "time.sleep(job['sleep'])\n"
        "sys.exit(job['exit'])\n")
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    jobs = [{"id": 0, "rows": 2, "sleep": 0, "exit": 3}, {"id": 1, "rows": 1, "sleep": 60, "exit": 0}]
    got = []
    with pytest.raises(RuntimeError, match="worker 0 exited with 3"):
        run_workers("fake_eval_worker", jobs, "test:", ProgressReport("m", 3, lambda _: None),
                    lambda rows: "", on_row=got.append)
    assert sorted((r["worker"], r["k"]) for r in got) == [(0, 0), (0, 1), (1, 0)]


def test_resume_without_the_results_path_is_refused():
    from lcb_ros.cli import main

    with pytest.raises(SystemExit, match="give --json"):
        main(["eval", "--resume"])
