"""`lcb train curves`: runs' JSONL logs -> curves PNG and a first/last-fifth table; bad input named."""
import json

import pytest

from lcb_ros.training.curves import read_run, running_mean, write_curves


def write_log(run_dir, rows, name="log.jsonl", tail=""):
    run_dir.mkdir(parents=True)
    (run_dir / name).write_text("".join(json.dumps(r) + "\n" for r in rows) + tail)
    return run_dir


def test_table_and_plot_of_a_chain_of_runs(tmp_path):
    a = write_log(tmp_path / "R1", [{"step": s, "loss": 10.0 - s, "lm": 1.0, "s_per_step": 20.0 + s} for s in range(1, 11)])
    b = write_log(tmp_path / "R2", [{"step": s, "loss": 1.0, "policy": 0.5} for s in range(5, 30, 5)],
                  tail='{"step": 30, "loss"')  # killed while writing its last line
    png, md_path, md = write_curves([a, b], tmp_path / "out" / "c.png", chain=True, smooth=2)
    assert png.read_bytes()[:4] == b"\x89PNG" and md_path.read_text().startswith("# Training curves: R1, R2")
    rows = {line.split(" | ")[0].strip("| "): line for line in md.splitlines() if line.startswith("| R")}
    # R1's loss: mean of its first two logged values (9, 8) -> of its last two (1, 0); median s/step
    assert "| R1 | 10 | 10 | 26.0 | 8.5 → 0.5 | 1 → 1 | – |" in rows["R1"]
    assert "| R2 | 5 | 25 | – | 1 → 1 | – | 0.5 → 0.5 |" in rows["R2"]
    assert "Lines skipped as unreadable (a run killed while writing): R2: 1" in md
    assert read_run(b / "log.jsonl").name == "R2"


def test_policy_logs_are_read_and_the_keys_default_to_their_loss_terms(tmp_path):
    run = write_log(tmp_path / "pol", [{"step": 500, "lr": 1e-3, "seconds": 19.5, "mse": 0.38, "l1_m": 0.009}],
                    name="train_log.jsonl")
    md = write_curves([run], tmp_path / "p.png")[2]
    assert "mse (first → last fifth)" in md and "l1_m" in md and "lr" not in md.split("\n")[0]


@pytest.mark.parametrize("kwargs, named", [({"keys": ["clip"]}, r"\['clip'\].*\['loss'\]"),
                                           ({"smooth": 0}, "smooth.*0"), ({"out": "c.svg"}, "'c.svg'")])
def test_bad_requests_name_the_value(tmp_path, kwargs, named):
    run = write_log(tmp_path / "R1", [{"step": 1, "loss": 1.0}])
    out = kwargs.pop("out", tmp_path / "c.png")
    with pytest.raises(ValueError, match=named):
        write_curves([run], out, **kwargs)


def test_a_directory_without_a_log_is_named(tmp_path):
    with pytest.raises(ValueError, match="'.*empty' has no training log"):
        read_run(tmp_path / "empty")


def test_running_mean():
    assert running_mean([1.0, 3.0, 5.0, 7.0], 2) == [1.0, 2.0, 4.0, 6.0]
