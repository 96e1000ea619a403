"""`lcb eval`'s kept episodes (`journal.py`): never overwritten, never mixed with other settings, and
kept also when a worker fails. A stopped run resumed end to end is in test_eval_loop.py."""
import pytest

from lcb_ros.evaluation.journal import EpisodeJournal
from lcb_ros.evaluation.workers import ProgressReport, run_workers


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


def test_sigterm_unwinds_like_ctrl_c_so_the_last_rows_are_kept(tmp_path):
    import os
    import signal

    from lcb_ros.cli_eval import _stop_cleanly_on_sigterm

    before = signal.getsignal(signal.SIGTERM)
    try:
        _stop_cleanly_on_sigterm(tmp_path / "r.json.episodes.jsonl")
        with pytest.raises(SystemExit, match="kept in .*r.json.episodes.jsonl"):
            os.kill(os.getpid(), signal.SIGTERM)   # the handler runs here, in the main thread
    finally:
        signal.signal(signal.SIGTERM, before)
