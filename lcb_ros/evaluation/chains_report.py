"""`lcb eval report` for Panda chain results (`lcb eval --robot panda --chains N --json …`).

The CALVIN-style table (success for 1…5 in a row, average length), per-task success inside the
chains, and with a second results file a paired comparison: both runs sample the same chains from
the same seeds, so each chain can be compared with itself (went further, the same, less far).
"""
from __future__ import annotations

import json
from pathlib import Path

from lcb_ros.evaluation.chains import completed_in_a_row
from lcb_ros.evaluation.chains import markdown as chains_table
from lcb_ros.evaluation.chains import result_entries as _methods
from lcb_ros.evaluation.report import config_differences, provenance


def is_chain_results(results: dict) -> bool:
    return results.get("protocol") == "chains"


def _per_task(results: dict, methods: list[str]) -> list[str]:
    tasks = sorted({t for m in methods for t in results[m].get("per_task", {})})
    if not tasks:
        return []
    lines = ["| task | " + " | ".join(methods) + " |", "|---" * (len(methods) + 1) + "|"]
    for t in tasks:
        cells = []
        for m in methods:
            e = results[m].get("per_task", {}).get(t)
            cells.append(f"{e['successes']}/{e['attempts']}" if e else "–")
        lines.append(f"| {t} | " + " | ".join(cells) + " |")
    return ["", "Per task (successes / attempts inside the chains):", ""] + lines


def chains_markdown(results: dict) -> str:
    methods = _methods(results)
    if not methods:
        raise ValueError(f"the chain results hold no method with an average length (keys: {sorted(results)})")
    lines = [chains_table(results)] + _per_task(results, methods) + _ros_rates(results, methods)
    config = results.get("config")
    if config:
        lines += ["", "Config: `" + json.dumps(config, sort_keys=True) + "`"]
    lines += provenance(results, "")
    return "\n".join(lines) + "\n"


def _lengths(results: dict, method: str) -> dict:
    """chain seed -> subtasks completed in a row, from the stored chains."""
    return {c["seed"]: completed_in_a_row(c["subtasks"])
            for c in results.get("chains_detail", {}).get(method, [])}


def _ros_rates(results: dict, methods: list[str]) -> list[str]:
    """`--ros` runs: per chain, what its bag shows (rates in ROS time, every status answered)."""
    rows = [(m, c) for m in methods for c in results.get("chains_detail", {}).get(m, []) if "policy_hz" in c]
    if not rows:
        return []
    lines = ["", "From each chain's bag (ROS time):", "",
             "| method | chain seed | in a row | policy Hz | sim Hz | actions / statuses | latents |",
             "|---|---|---|---|---|---|---|"]
    for m, c in rows:
        lines.append(f"| {m} | {c['seed']} | {completed_in_a_row(c['subtasks'])} | {c['policy_hz']:.2f} | "
                     f"{c['sim_hz']:.2f} | {c['actions']} / {c['statuses']} | {c.get('latents', 0)} |")
    return lines


def chains_comparison(results: dict, baseline: dict, names: tuple[str, str] = ("this run", "baseline")) -> str:
    """Markdown: per method in both, the average lengths, their difference and ratio; on the chain
    seeds both stored, both average lengths over those chains alone and how many chains went
    further here, as far, and less far; config differences."""
    if not is_chain_results(baseline):
        raise ValueError(f"the comparison file holds protocol {baseline.get('protocol')!r}, not 'chains'")
    methods = [m for m in _methods(results) if m in _methods(baseline)]
    if not methods:
        raise ValueError(f"no method in both results (here: {_methods(results)}, baseline: {_methods(baseline)})")
    lines = [f"| method | {names[0]} | {names[1]} | difference | ratio | shared chains | "
             f"{names[0]} / {names[1]} on them | further / as far / less far |", "|---" * 8 + "|"]
    for m in methods:
        a, b = results[m]["average_length"], baseline[m]["average_length"]
        here, there = _lengths(results, m), _lengths(baseline, m)
        shared = sorted(set(here) & set(there))
        paired = "– | – | –"
        if shared:
            further = sum(here[s] > there[s] for s in shared)
            less = sum(here[s] < there[s] for s in shared)
            mean_here = sum(here[s] for s in shared) / len(shared)
            mean_there = sum(there[s] for s in shared) / len(shared)
            paired = (f"{len(shared)} | {mean_here:.2f} / {mean_there:.2f} | "
                      f"{further} / {len(shared) - further - less} / {less}")
        ratio = f"{a / b:.2f}" if b > 0 else "–"
        lines.append(f"| {m} | {a:.2f} | {b:.2f} | {a - b:+.2f} | {ratio} | {paired} |")
    lines += ["", config_differences(results, baseline, names)]
    lines += provenance(baseline, f"{names[1]} ", ("checkpoint", "commit", "machine", "command"))
    return "\n".join(lines) + "\n"


def chains_plot(results: dict, path: Path) -> None:
    """Bars: success for 1…5 in a row, one bar per method (the CALVIN figure's layout)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    methods = _methods(results)
    width = 0.8 / max(1, len(methods))
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    x = np.arange(1, 6)
    for i, m in enumerate(methods):
        rates = [results[m]["success_in_a_row"][str(k)] for k in x]
        label = f"{m} (avg. len. {results[m]['average_length']:.2f})"
        ax.bar(x + (i - (len(methods) - 1) / 2) * width, rates, width, label=label)
    ax.set_xticks(x, [f"{k} in a row" for k in x], fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
