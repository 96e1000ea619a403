"""One evaluation worker process: `python -m lcb_ros.evaluation.worker JOB.json OUT.jsonl`; each
episode's outcome is appended to OUT.jsonl when it ends (`workers.py`)."""
import json
import sys
from pathlib import Path

from lcb_ros.evaluation.evaluate import run_specs
from lcb_ros.evaluation.loop import EvalConfig
from lcb_ros.evaluation.workers import line_writer


def main(argv=None) -> int:
    job_path, out_path = (argv or sys.argv[1:])[:2]
    job = json.loads(Path(job_path).read_text())
    cfg = EvalConfig(**job["config"])
    specs = [tuple(s) for s in job["specs"]]
    # Each worker gets one core: two workers on two cores beat one worker on two threads.
    with Path(out_path).open("w") as out:
        write = line_writer(out)
        run_specs(cfg, job["method"], Path(job["checkpoint"]), specs, num_threads=1,
                  on_outcome=lambda outcome: write(outcome.to_json()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
