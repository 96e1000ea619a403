"""The report's chat table: `<ACT>` reliability, chat retention and z_ACT retrieval per planner.

It reads the JSON that `benchmarks/act_reliability.py` writes (a "main" planner and optionally a
"compare" one, e.g. trained without replay), so the success table and the chat table that answer
"does chat survive fine-tuning?" sit in one report.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

# (key of a planner's entry, column heading, key of the count the rate is over)
COLUMNS = (
    ("act_rate_short", "`<ACT>` on held-out requests, short mode", "actionable_requests"),
    ("act_rate_full", "`<ACT>`, full mode", "full_subset"),
    ("general_act_rate", "`<ACT>` on general prompts", "general_prompts"),
    ("retention_cosine_mean", "chat retention: cosine to the base model's answer", None),
    ("action_like_answers", "general answers that read as an action", "general_prompts"),
    ("z_top1", "z_ACT top-1 retrieval", "z_groups"),
)


def load_chat_runs(path: Path) -> tuple[dict, list[tuple[str, dict]]]:
    """The file's payload and its planners as (role, entry) pairs; a file of another kind is refused."""
    data = json.loads(Path(path).read_text())
    if data.get("benchmark") != "act_reliability":
        raise ValueError(f"{path} is not a benchmarks/act_reliability.py result "
                         f"(its 'benchmark' is {data.get('benchmark')!r})")
    runs = [(role, data[role]) for role in ("main", "compare") if isinstance(data.get(role), dict)]
    if not runs:
        raise ValueError(f"{path} holds no planner entry ('main' or 'compare'; keys: {sorted(data)})")
    return data, runs


def _cell(entry: dict, key: str, count_key: str | None) -> str:
    value = entry.get(key)
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"   # that part was not run (e.g. --chat-only)
    if key == "z_top1":
        return f"{value:.3f} ({entry.get('z_groups', '?')} groups of {entry.get('z_group_size', '?')})"
    count = entry.get(count_key) if count_key else None
    return f"{value:.3f}" + (f" ({count})" if count else "")


def chat_markdown(paths) -> str:
    """One row per planner in each file, then each file's commit and data."""
    header = "| planner | file | " + " | ".join(h for _, h, _ in COLUMNS) + " |"
    lines = [header, "|---" * (len(COLUMNS) + 2) + "|"]
    sources = []
    for path in paths:
        data, runs = load_chat_runs(path)
        for role, entry in runs:
            cells = [_cell(entry, key, count) for key, _, count in COLUMNS]
            lines.append(f"| `{entry.get('checkpoint', role)}` | `{Path(path).name}` | " + " | ".join(cells) + " |")
        sources.append(f"- `{Path(path).name}`: commit `{str(data.get('commit', '?'))[:10]}`, "
                       f"held-out data `{data.get('data', '?')}`")
    lines += ["", "Rates with their counts in brackets; – = not run. Written by "
              "`python benchmarks/act_reliability.py` (retention: MiniLM cosine between the planner's "
              "answer and the base LLM's own answer to the same general prompt)."] + sources
    return "\n".join(lines) + "\n"
