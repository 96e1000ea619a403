"""`lcb train curves RUN [RUN ...]`: training curves and a summary table from runs' JSONL logs.

Every trainer here writes one JSON line per logged step (`log.jsonl` for the planner trainers,
`train_log.jsonl` for the policy ones). This reads them back, draws one panel per quantity (one
line per run, or with `chain` the runs end to end on one step axis, as a recipe trains them:
each run starts from the last one's checkpoint), and writes a markdown table of each quantity's
mean over the first and over the last fifth of each run. A run killed mid-write can leave half a
line: such lines are skipped and counted, never fatal.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

LOG_NAMES = ("log.jsonl", "train_log.jsonl")
# what each trainer calls its loss terms, drawn when no --keys are given and a log has them
LOSS_KEYS = ("loss", "lm", "clip", "align", "policy", "mse", "l1_m", "z_top1")
NOT_CURVES = ("step", "lr", "seconds", "s_per_step")


@dataclass
class RunLog:
    """One run's logged steps."""

    name: str
    path: Path
    rows: list[dict] = field(default_factory=list)
    skipped_lines: int = 0

    def series(self, key: str) -> tuple[list[int], list[float]]:
        points = [(r["step"], float(r[key])) for r in self.rows
                  if isinstance(r.get(key), (int, float)) and not isinstance(r.get(key), bool)
                  and math.isfinite(float(r[key]))]
        return [p[0] for p in points], [p[1] for p in points]

    def numeric_keys(self) -> list[str]:
        keys = {k for r in self.rows for k, v in r.items()
                if isinstance(v, (int, float)) and not isinstance(v, bool) and k not in NOT_CURVES}
        return sorted(keys)


def read_run(path: str | Path) -> RunLog:
    """A run directory (or its log file) -> RunLog. ValueError naming the path if there is no log."""
    path = Path(path)
    log = path if path.is_file() else next((path / n for n in LOG_NAMES if (path / n).is_file()), None)
    if log is None:
        raise ValueError(f"{str(path)!r} has no training log ({' or '.join(LOG_NAMES)})")
    run = RunLog(name=(path.name if path.is_dir() else path.parent.name), path=log)
    for line in log.read_text().splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            run.skipped_lines += 1
            continue
        if isinstance(row, dict) and isinstance(row.get("step"), int):
            run.rows.append(row)
        else:
            run.skipped_lines += 1
    if not run.rows:
        raise ValueError(f"{str(log)!r} holds no logged step")
    return run


def default_keys(runs: list[RunLog]) -> list[str]:
    present = [k for k in LOSS_KEYS if any(k in r.numeric_keys() for r in runs)]
    return present or sorted({k for r in runs for k in r.numeric_keys()})


def running_mean(values: list[float], window: int) -> list[float]:
    out, total = [], 0.0
    for i, v in enumerate(values):
        total += v - (values[i - window] if i >= window else 0.0)
        out.append(total / min(i + 1, window))
    return out


def plot(runs: list[RunLog], keys: list[str], path: Path, chain: bool = False, smooth: int = 1) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = min(3, len(keys))
    rows = math.ceil(len(keys) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
    for ax, key in zip(axes.flat, keys):
        offset = 0
        for run in runs:
            steps, values = run.series(key)
            if steps:
                ax.plot([s + offset for s in steps], running_mean(values, smooth), label=run.name, lw=1.2)
            if chain:
                offset += max((r["step"] for r in run.rows), default=0)
        ax.set_title(key, fontsize=9)
        ax.set_xlabel("step" + (" (runs end to end)" if chain else ""), fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(keys):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summary_markdown(runs: list[RunLog], keys: list[str]) -> str:
    """Per run: logged steps, median seconds per step when logged, and each key's mean over the
    first fifth of the logged steps -> over the last fifth."""
    lines = ["| run | steps logged | last step | s/step (median) | "
             + " | ".join(f"{k} (first → last fifth)" for k in keys) + " |",
             "|---" * (4 + len(keys)) + "|"]
    for run in runs:
        speeds = sorted(float(r["s_per_step"]) for r in run.rows if isinstance(r.get("s_per_step"), (int, float)))
        speed = f"{speeds[len(speeds) // 2]:.1f}" if speeds else "–"
        cells = []
        for key in keys:
            _, values = run.series(key)
            k = max(1, len(values) // 5)  # one logged batch is noisy: a fifth of the run each side
            cells.append(f"{sum(values[:k]) / k:.3g} → {sum(values[-k:]) / k:.3g}" if values else "–")
        lines.append(f"| {run.name} | {len(run.rows)} | {run.rows[-1]['step']} | {speed} | " + " | ".join(cells) + " |")
    skipped = [f"{r.name}: {r.skipped_lines}" for r in runs if r.skipped_lines]
    if skipped:
        lines += ["", "Lines skipped as unreadable (a run killed while writing): " + ", ".join(skipped)]
    return "\n".join(lines) + "\n"


def write_curves(paths: list[str | Path], out: str | Path, keys: list[str] | None = None, chain: bool = False,
                 smooth: int = 1) -> tuple[Path, Path, str]:
    """Read the runs, write OUT (PNG) and OUT with .md; return both paths and the markdown."""
    if smooth < 1:
        raise ValueError(f"smooth must be >= 1 logged steps, got {smooth!r}")
    runs = [read_run(p) for p in paths]
    keys = list(keys or default_keys(runs))
    missing = [k for k in keys if not any(run.series(k)[0] for run in runs)]
    if missing:
        available = sorted({k for r in runs for k in r.numeric_keys()})
        raise ValueError(f"no run logged {missing}; they log {available}")
    png = Path(out)
    if png.suffix.lower() != ".png":
        raise ValueError(f"--out must name a .png file, got {str(out)!r}")
    png.parent.mkdir(parents=True, exist_ok=True)
    plot(runs, keys, png, chain, smooth)
    md = summary_markdown(runs, keys)
    md_path = png.with_suffix(".md")
    md_path.write_text(f"# Training curves: {', '.join(r.name for r in runs)}\n\n{md}\n![curves]({png.name})\n")
    return png, md_path, md


def register_commands(train) -> None:
    p = train.add_parser("curves", help="training curves (PNG) and a first/last table (markdown) from runs' "
                                        "JSONL logs", description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", help="run directories (or their log.jsonl / train_log.jsonl), in order")
    p.add_argument("--out", required=True, help="PNG to write; the table goes beside it as .md")
    p.add_argument("--keys", nargs="+", help=f"quantities to draw (default: the loss terms logged, of {LOSS_KEYS})")
    p.add_argument("--chain", action="store_true", help="runs end to end on one step axis (a recipe's chain)")
    p.add_argument("--smooth", type=int, default=1, help="running mean over N logged steps (default 1: raw)")
    p.set_defaults(func=cmd_curves)


def cmd_curves(args) -> int:
    import sys

    try:
        png, md_path, md = write_curves(args.runs, args.out, args.keys, args.chain, args.smooth)
    except ValueError as exc:
        print(f"lcb train curves: {exc}", file=sys.stderr)
        return 2
    print(md)
    print(f"wrote {png}\nwrote {md_path}")
    return 0
