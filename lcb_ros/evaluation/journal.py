"""The finished episodes of one `lcb eval --json PATH` run, kept as they end in PATH.episodes.jsonl.

A full-mode sort evaluation takes hours, and the results JSON is written only when the last
method ends. The journal keeps each episode's outcome as soon as it is known, so a run stopped by
Ctrl-C, a lost session or a crash keeps what it had done, and `lcb eval --resume` runs only the
rest. Its first line says what the episodes were run with (config, checkpoint, commit); a resume
with anything else is refused, naming the difference, because the results would mix two runs.
The journal is deleted once the results JSON is written: by then the JSON holds every episode.
"""
from __future__ import annotations

import json
from pathlib import Path

JOURNAL_VERSION = 1
# Fields of EvalConfig that do not change an episode's outcome (the workers only share them out).
NOT_IN_RESULT = ("workers",)


def journal_path(results_json: Path) -> Path:
    results_json = Path(results_json)
    return results_json.with_name(results_json.name + ".episodes.jsonl")


def _header(config: dict, checkpoint: Path, commit: str) -> dict:
    """As it reads back from the file (tuples become lists), so a header compares with a stored one."""
    return json.loads(json.dumps({"lcb_eval_journal": JOURNAL_VERSION, "commit": commit, "checkpoint": str(Path(checkpoint).resolve()),
            "config": {k: v for k, v in config.items() if k not in NOT_IN_RESULT}}))


def _differences(old: dict, new: dict) -> list[str]:
    diffs = [f"{k}: {old.get(k)!r} then, {new[k]!r} now" for k in ("lcb_eval_journal", "commit", "checkpoint")
             if old.get(k) != new[k]]
    old_cfg, new_cfg = old.get("config", {}), new["config"]
    diffs += [f"config.{k}: {old_cfg.get(k)!r} then, {new_cfg.get(k)!r} now"
              for k in sorted(set(old_cfg) | set(new_cfg)) if old_cfg.get(k) != new_cfg.get(k)]
    return diffs


class EpisodeJournal:
    """Append-only: one header line, then one line per finished episode, {"method": m, **outcome}."""

    def __init__(self, path: Path, header: dict, rows: list[dict]):
        self.path, self.header = Path(path), header
        self._done: dict[str, dict[tuple[str, int], dict]] = {}
        for row in rows:
            self._remember(row)

    @classmethod
    def open(cls, path: Path, config: dict, checkpoint: Path, commit: str, resume: bool) -> "EpisodeJournal":
        """A new journal, or with `resume` the one a stopped run left at `path`. A journal that is
        there without `resume` is refused rather than overwritten: it holds a stopped run's episodes."""
        path, header = Path(path), _header(config, checkpoint, commit)
        if not path.exists():
            if resume:
                raise FileNotFoundError(f"--resume: no stopped run to continue at {path}")
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(header) + "\n")
            return cls(path, header, [])
        if not resume:
            raise FileExistsError(f"{path} holds the episodes of a stopped run: pass --resume to continue it, "
                                  f"or delete it to start again")
        text = path.read_text()
        lines = text.splitlines()
        try:
            old = json.loads(lines[0]) if lines else {}
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: the first line is not a journal header ({e})") from None
        diffs = _differences(old, header)
        if diffs:
            raise ValueError(f"--resume: {path} was run with other settings, and the results would mix two "
                             f"runs ({'; '.join(diffs)}); delete it to start again")
        rows = []
        for k, line in enumerate(lines[1:], start=2):
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                if k != len(lines):   # only the last line can be cut short, by the stop itself
                    raise ValueError(f"{path} line {k} is not JSON: {line[:80]!r}") from None
        journal = cls(path, header, rows)
        if not text.endswith("\n"):
            journal._rewrite(rows)   # drop the cut line so the next append starts on its own line
        return journal

    def _remember(self, row: dict) -> None:
        outcome = {k: v for k, v in row.items() if k != "method"}
        self._done.setdefault(row["method"], {})[(row["family"], int(row["seed"]))] = outcome

    def _rewrite(self, rows: list[dict]) -> None:
        kept = [json.dumps(self.header)] + [json.dumps(r) for r in rows]
        self.path.write_text("\n".join(kept) + "\n")

    def done(self, method: str) -> dict[tuple[str, int], dict]:
        """(family, seed) → the outcome row of each episode of `method` already finished."""
        return dict(self._done.get(method, {}))

    def append(self, method: str, outcome: dict) -> None:
        row = {"method": method, **outcome}
        with self.path.open("a") as f:
            f.write(json.dumps(row) + "\n")
        self._remember(row)
