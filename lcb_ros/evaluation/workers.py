"""The evaluations' worker processes. Each `python -m MODULE JOB.json OUT.jsonl` gets its share of
the items in a JSON job file and appends one JSON line per finished item to OUT.jsonl, so the
parent can say how far they have got while they run. JSON only: no pickle across processes."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


class ProgressReport:
    """Says how far a method's items have got, about every tenth of them: a full run spends most
    of an hour on one method, and a silent hour looks like a hang."""

    def __init__(self, method: str, total: int, progress, unit: str = "episodes"):
        self.method, self.total, self.progress, self.unit = method, total, progress, unit
        self.every = max(1, total // 10)
        self.t0, self.said = time.perf_counter(), 0

    def update(self, done: int, note: str) -> None:
        if done - self.said >= self.every or (done == self.total and self.said < done):
            self.said = done
            self.progress(f"{self.method}: {done}/{self.total} {self.unit}, {note}, "
                          f"{(time.perf_counter() - self.t0) / 60:.1f} min")


def read_lines(path: Path) -> list[dict]:
    """The items a worker has written so far (a line still being written is left for later)."""
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return rows


def line_writer(out):
    """The worker's side: a callable that appends one item to the open OUT.jsonl file."""
    def write(row: dict) -> None:
        out.write(json.dumps(row) + "\n")
        out.flush()
    return write


def run_workers(module: str, jobs: list[dict], label: str, report: ProgressReport, note,
                on_row=None) -> list[dict]:
    """Run one worker per job; `note(rows)` is the progress line's summary of the rows so far, and
    `on_row(row)` is called once per row as it is read, also when the run stops on an error or
    Ctrl-C (so a caller can keep them). Returns every worker's rows; a worker that fails stops the
    others and raises, naming it."""
    with tempfile.TemporaryDirectory(prefix="lcb_eval_") as tmp:
        procs, outs = [], [Path(tmp) / f"out_{i}.jsonl" for i in range(len(jobs))]
        rows: list[dict] = []
        seen = [0] * len(jobs)

        def collect() -> None:
            for i, out in enumerate(outs):
                new = read_lines(out)[seen[i]:]
                seen[i] += len(new)
                rows.extend(new)
                for row in new if on_row is not None else ():
                    on_row(row)

        try:
            for i, job in enumerate(jobs):
                job_path = Path(tmp) / f"job_{i}.json"
                job_path.write_text(json.dumps(job))
                procs.append(subprocess.Popen([sys.executable, "-m", module, str(job_path), str(outs[i])],
                                              env=os.environ.copy()))
            while True:
                running = [p for p in procs if p.poll() is None]
                collect()
                report.update(len(rows), note(rows))
                failed = [i for i, p in enumerate(procs) if p.returncode not in (None, 0)]
                if failed:
                    raise RuntimeError(f"{label} worker {failed[0]} exited with {procs[failed[0]].returncode}")
                if not running:   # every worker had exited before the read above: its lines are all in
                    return rows
                time.sleep(2.0)
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait()
            collect()
