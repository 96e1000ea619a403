"""`lcb eval report`: results JSON -> markdown tables in the paper's layout + bar plots (PNG)."""
from __future__ import annotations

import json
from pathlib import Path

# The paper's Table I column order and headings, keyed by simulator family name.
TABLE1_COLUMNS = (
    ("block_to_block", "block to block"),
    ("block_next_to_block", "block to block relative location"),
    ("separate", "separate"),
    ("block_to_relative_location", "block to relative location"),
    ("block_to_absolute_location", "block to absolute location"),
)
OTHER_COLUMNS = (("point_to_block", "point to block"), ("reasoning", "reasoning"), ("sort", "sort"))
METHOD_LABELS = {
    "oracle-language": "language-conditioned policy alone (oracle instruction)",
    "frozen-llm": "policy + frozen LLM (few-shot language)",
    "finetuned-llm": "policy + LLM fine-tuned to emit the instruction",
    "lcb": "LCB (z_ACT)",
}


def method_label(method: str, results: dict) -> str:
    """The method's row name; an oracle read at the planner's rate says so (it is another ceiling)."""
    config = results.get("config") or {}
    if method == "oracle-language" and config.get("oracle_rate") == "replan":
        on_goal = " and when the policy reaches its goal" if config.get("replan_on_goal") else ""
        return f"language-conditioned policy alone (oracle instruction every {config['replan_every']} steps{on_goal})"
    return METHOD_LABELS.get(method, method)


def _methods(results: dict) -> list[str]:
    return [k for k, v in results.items() if isinstance(v, dict) and any(
        isinstance(x, dict) and "success_rate" in x for x in v.values())]


def _cell(entry: dict | None) -> str:
    if entry is None:
        return "–"
    lo, hi = entry["ci95"]
    return f"{entry['success_rate']:.2f} [{lo:.2f}, {hi:.2f}]"


def markdown(results: dict) -> str:
    methods = _methods(results)
    lines = []
    # Table I's layout only when an LT5 family was run: a row of dashes says nothing.
    if any(f in results[m] for m in methods for f, _ in TABLE1_COLUMNS):
        lines += ["| model | " + " | ".join(h for _, h in TABLE1_COLUMNS) + " | avg |",
                  "|---" * (len(TABLE1_COLUMNS) + 2) + "|"]
        for m in methods:
            row = [_cell(results[m].get(f)) for f, _ in TABLE1_COLUMNS]
            avg = results[m].get("mean_lt5")
            avg_cell = f"{avg:.2f}" if avg is not None else "–"
            lines.append(f"| {method_label(m, results)} | " + " | ".join(row) + f" | {avg_cell} |")
    others = [(f, h) for f, h in OTHER_COLUMNS if any(f in results[m] for m in methods)]
    if others:
        lines += ([""] if lines else []) + ["| model | " + " | ".join(h for _, h in others) + " |",
                                            "|---" * (len(others) + 1) + "|"]
        for m in methods:
            lines.append(f"| {method_label(m, results)} | "
                         + " | ".join(_cell(results[m].get(f)) for f, _ in others) + " |")
    lines += ["", "Success rate with Wilson 95 % interval; episodes per cell: "
              + ", ".join(sorted({str(e['episodes']) for m in methods for e in results[m].values()
                                  if isinstance(e, dict) and 'episodes' in e}))]
    lines += progress_lines(results)
    paired = paired_lines(results)
    if paired:
        lines += [""] + paired
    lines += throughput_lines(results)
    config = results.get("config")
    if config:
        lines += ["", "Config: `" + json.dumps(config, sort_keys=True) + "`"]
    lines += provenance(results, "")
    return "\n".join(lines) + "\n"


def progress_lines(results: dict) -> list[str]:
    """Markdown table for the long-horizon families (more than one sub-goal, e.g. sort): how far
    the episodes got, and in how many a block the task needs ended beyond the effector's reach,
    which makes the episode unsolvable (a count of "–" is an older file that did not record it)."""
    rows = []
    for m in _methods(results):
        by_family: dict[str, list[dict]] = {}
        for e in results.get("episodes", {}).get(m, []):
            if e.get("subgoals", 1) > 1:
                by_family.setdefault(e["family"], []).append(e)
        for family, episodes in by_family.items():
            done = [e["subgoals_done"] for e in episodes]
            lost = [e.get("blocks_stranded") for e in episodes]
            lost_cell = "–" if None in lost else f"{sum(n > 0 for n in lost)} of {len(episodes)}"
            failed_lost = "–" if None in lost else str(sum(n > 0 and not e["success"] for n, e in zip(lost, episodes)))
            needed = sum(e["subgoals"] for e in episodes)   # a request may name fewer colours
            rows.append(f"| {method_label(m, results)} | {family} | {sum(done)} of {needed} "
                        f"({sum(done) / needed:.2f}) | {lost_cell} | {failed_lost} |")
    if not rows:
        return []
    return ["", "| model | family | sub-goals held at the end, all episodes | episodes with a needed block beyond reach "
            "| failures with one |", "|---|---|---|---|---|"] + rows


def throughput_lines(results: dict) -> list[str]:
    """Markdown table: how long each method's episodes took, and simulated over wall time."""
    rows = [(m, results[m]["throughput"]) for m in _methods(results) if "throughput" in results[m]]
    if not rows:
        return []
    lines = ["", "| model | wall time | episodes per minute | simulated / wall time |", "|---|---|---|---|"]
    for m, t in rows:
        lines.append(f"| {method_label(m, results)} | {t['wall_seconds'] / 60:.1f} min | "
                     f"{t['episodes_per_minute']:.1f} | {t['sim_time_over_wall_time']:.1f}× |")
    total = sum(t["wall_seconds"] for _, t in rows)
    return lines + ["", f"Wall time of the run: {total / 60:.1f} min (sim time: success does not depend on it)."]


def paired_lines(results: dict) -> list[str]:
    """Markdown lines: each method against a reference on the episodes both ran (same family and
    seed; the LT5 families when there are any, as the mean): how many only one of them solved, and
    the exact McNemar p-value of that split, and the difference in success with its 95 % interval
    (stats.paired_difference_interval). The reference is oracle-language when the run has it,
    else the run's first method."""
    from lcb_ros.evaluation.stats import mcnemar_exact
    from sim_bridge.constants import LT5

    methods = _methods(results)
    ref = "oracle-language" if "oracle-language" in methods else (methods[0] if methods else None)
    ref_name = ("the oracle instruction" + (" at the planner's rate" if (results.get("config") or {}).get(
        "oracle_rate") == "replan" else "")) if ref == "oracle-language" else METHOD_LABELS.get(ref, ref)
    reference = _episode_outcomes(results, ref)
    lines = []
    for m in methods:
        here = _episode_outcomes(results, m)
        shared = sorted(set(here) & set(reference))
        if m == ref or not shared:
            continue
        scope = "episodes"
        if any(f in LT5 for f, _ in shared):
            shared, scope = [k for k in shared if k[0] in LT5], "LT5 episodes"
        only_m = sum(here[k] and not reference[k] for k in shared)
        only_ref = sum(reference[k] and not here[k] for k in shared)
        lines.append(f"- {METHOD_LABELS.get(m, m)} against {ref_name}, paired by episode: "
                     f"{len(shared)} shared {scope}, {only_m} solved by it alone, {only_ref} by "
                     f"{ref_name} alone; exact McNemar p = {mcnemar_exact(only_m, only_ref):.2g}; "
                     f"difference {_points_with_interval(only_m, only_ref, len(shared))}")
    return lines


def _points_with_interval(only_first: int, only_second: int, shared: int) -> str:
    from lcb_ros.evaluation.stats import paired_difference_interval

    lo, hi = paired_difference_interval(only_first, only_second, shared)
    return (f"{100 * (only_first - only_second) / shared:+.1f} points, 95 % interval "
            f"[{100 * lo:+.1f}, {100 * hi:+.1f}]")


def _episode_outcomes(results: dict, method: str) -> dict:
    return {(e["family"], e["seed"]): bool(e["success"]) for e in results.get("episodes", {}).get(method, [])}


def comparison(results: dict, baseline: dict, names: tuple[str, str] = ("this run", "baseline"),
               baseline_method: str | None = None) -> str:
    """Markdown: per method and family in both, success here, in `baseline`, and the difference in
    points; the config keys that differ; and, where both stored their episodes, how many of the
    shared (family, seed) episodes ended the same way, with the exact McNemar test of the split.
    With `baseline_method`, every method here is set against that one method of the baseline
    (e.g. LCB here against oracle-language run separately on the same seeds)."""
    from lcb_ros.evaluation.stats import mcnemar_exact

    if baseline_method is not None:
        if baseline_method not in _methods(baseline):
            raise ValueError(f"--against-method {baseline_method!r} is not in {names[1]} "
                             f"(it has {_methods(baseline)})")
        pairs = [(m, baseline_method) for m in _methods(results)]
    else:
        pairs = [(m, m) for m in _methods(results) if m in _methods(baseline)]
    if not pairs:
        raise ValueError(f"no method in both results (here: {_methods(results)}, baseline: {_methods(baseline)}); "
                         f"--against-method names the baseline's method to compare with")

    def label(m, b):
        return METHOD_LABELS.get(m, m) if m == b else f"{METHOD_LABELS.get(m, m)} vs {METHOD_LABELS.get(b, b)}"

    lines = [f"| model | family | {names[0]} | {names[1]} | difference (points) |", "|---|---|---|---|---|"]
    for m, b in pairs:
        for f, h in TABLE1_COLUMNS + OTHER_COLUMNS:
            here, there = results[m].get(f), baseline[b].get(f)
            if here is None or there is None:
                continue
            diff = 100 * (here["success_rate"] - there["success_rate"])
            lines.append(f"| {label(m, b)} | {h} | {_cell(here)} | {_cell(there)} | {diff:+.0f} |")
        here, there = results[m].get("mean_lt5"), baseline[b].get("mean_lt5")
        if here is not None and there is not None:
            lines.append(f"| {label(m, b)} | **mean LT5** | {here:.2f} | {there:.2f} | {100 * (here - there):+.0f} |")
    lines += ["", config_differences(results, baseline, names)]
    for m, b in pairs:
        here, there = _episode_outcomes(results, m), _episode_outcomes(baseline, b)
        shared = sorted(set(here) & set(there))
        if shared:
            same = sum(here[k] == there[k] for k in shared)
            only_here = sum(here[k] and not there[k] for k in shared)
            only_there = sum(there[k] and not here[k] for k in shared)
            lines.append(f"- {label(m, b)}: {same} of {len(shared)} shared episodes "
                         f"(same family and seed) ended the same way; solved on them: "
                         f"{sum(here[k] for k in shared)} in {names[0]}, {sum(there[k] for k in shared)} in {names[1]}; "
                         f"{only_here} solved only in {names[0]}, {only_there} only in {names[1]}, exact McNemar "
                         f"p = {mcnemar_exact(only_here, only_there):.2g}; difference "
                         f"{_points_with_interval(only_here, only_there, len(shared))}")
    lines += provenance(baseline, f"{names[1]} ", ("commit", "machine", "command"))
    return "\n".join(lines) + "\n"


def config_differences(results: dict, baseline: dict, names: tuple[str, str]) -> str:
    """One markdown line: the config keys whose values differ between two results files (not workers)."""
    cfg_a, cfg_b = results.get("config", {}), baseline.get("config", {})
    differ = {k: (cfg_a.get(k), cfg_b.get(k)) for k in sorted(set(cfg_a) | set(cfg_b))
              if cfg_a.get(k) != cfg_b.get(k) and k != "workers"}
    return (f"Config differences ({names[0]} vs {names[1]}): "
            + (", ".join(f"`{k}`: {a!r} vs {b!r}" for k, (a, b) in differ.items()) or "none"))


def provenance(results: dict, label: str, keys=("commit", "machine", "checkpoint", "command")) -> list[str]:
    """Markdown lines naming where a results file came from (its commit, checkpoint, command)."""
    return [f"{label}{key}: `{results[key]}`" for key in keys if results.get(key)]


def bar_plot(results: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    methods = _methods(results)
    columns = [(f, h) for f, h in TABLE1_COLUMNS + OTHER_COLUMNS if any(f in results[m] for m in methods)]
    width = 0.8 / max(1, len(methods))
    fig, ax = plt.subplots(figsize=(2.0 + 1.4 * len(columns), 4.0))
    x = np.arange(len(columns))
    for i, m in enumerate(methods):
        rates, err = [], [[], []]
        for f, _ in columns:
            e = results[m].get(f)
            r = e["success_rate"] if e else 0.0
            lo, hi = e["ci95"] if e else (0.0, 0.0)
            rates.append(r)
            err[0].append(max(0.0, r - lo))
            err[1].append(max(0.0, hi - r))
        ax.bar(x + (i - (len(methods) - 1) / 2) * width, rates, width, yerr=err, capsize=2, label=m)
    ax.set_xticks(x, [h.replace(" ", "\n", 2) for _, h in columns], fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate (Wilson 95 %)")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_report(results_path: Path, out_dir: Path | None = None, against: Path | None = None,
                 chat=(), against_method: str | None = None) -> list[Path]:
    """RESULTS.md (table, and with `against` a comparison with that results file, method by method
    or each method against the baseline's `against_method`; with `chat`, the
    `<ACT>`-reliability / retention table of those act_reliability files) + RESULTS.png.
    Panda chain results (`"protocol": "chains"`) get the CALVIN-style table instead (chains_report)."""
    results = json.loads(Path(results_path).read_text())
    from lcb_ros.evaluation import chains_report  # here: chains_report imports this module
    if chains_report.is_chain_results(results):
        title, table, compare, plot = ("Panda chains", chains_report.chains_markdown,
                                       chains_report.chains_comparison, chains_report.chains_plot)
        if against_method:
            raise ValueError("--against-method compares the pushing families' results, not Panda chains")
    else:
        if not _methods(results):
            raise ValueError(f"{results_path} holds no per-method success results (keys: {sorted(results)})")
        title, table, compare, plot = "Evaluation", markdown, comparison, bar_plot
    out_dir = Path(out_dir or Path(results_path).parent)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = Path(results_path).stem
    md_path, png_path = out_dir / f"{stem}.md", out_dir / f"{stem}.png"
    text = f"# {title}: {stem}\n\n" + table(results)
    if against is not None:
        baseline = json.loads(Path(against).read_text())
        names = (stem, Path(against).stem)
        extra = {"baseline_method": against_method} if against_method else {}
        text += f"\n## Against `{Path(against).name}`\n\n" + compare(results, baseline, names, **extra)
    if chat:
        from lcb_ros.evaluation.chat_report import chat_markdown
        text += "\n## Chat: `<ACT>` reliability and retention\n\n" + chat_markdown(chat)
    md_path.write_text(text + f"\n![bars]({png_path.name})\n")
    plot(results, png_path)
    return [md_path, png_path]
