"""`lcb train recipe FILE --out DIR`: a chain of `lcb` commands that outlives a session.

Some planners are the end of several training runs, each from the last one's checkpoint (the sort
planner R27 was six, about 700 steps, and its files were lost with the machine that ran them).
A recipe writes that chain down once, as JSON, so it can be rerun from nothing and picked up where
it stopped:

    {"about": "what the chain makes and where its numbers are",
     "stages": [{"name": "data_sort", "command": ["data", "generate", ..., "--out", "{out}/data/sort"]},
                {"name": "R22", "command": ["train", "lcb", ..., "--steps", "100", "--out", "{out}/R22"]},
                {"name": "R23", "command": ["train", "lcb", "--init", "{out}/R22/planner", ...]}]}

In a command, `{out}` is the recipe's output directory and `{checkpoints}` the package's shipped
checkpoints. A stage {"name": ..., "link": {"dir": D, "parts": {"planner": P, ...}}} makes D a
checkpoint directory of symlinks (what `lcb eval --checkpoint` reads: policy/, planner/, ...).
Run the same command again after a stop (Ctrl-C, SIGTERM, a closed session):
- a `train lcb` / `train language-planner` stage that finished (its last save marks it) is
  skipped, and one stopped part way goes on with `--resume`;
- an `eval` stage whose `--json` is written is skipped, and one whose episode journal is there goes
  on with `--resume` (which `lcb eval` refuses if the commit changed since: the results would mix two);
- a `train policy` stage is done once its summary.json is written; one stopped part way runs again
  from its start, since the DAgger episodes it had collected are not kept (resumed, it would train
  on other data than an unbroken run);
- `data generate` and link stages run again: they keep what is done, and so do `train controller`
  and `train configure-policy`, which take seconds and write the same weights from the same input.
Each stage's command as the recipe writes it is kept in `DIR/recipe_state.json`. A rerun whose
command for a stage differs is refused, naming the stage, since its outputs came from the other
command. Stages run as child processes of this interpreter, one at a time, so each one's memory is
returned before the next.
"""
from __future__ import annotations

import difflib
import functools
import json
import os
import re
import shlex
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

TRAINING = (("train", "lcb"), ("train", "language-planner"))
POLICY_TRAINING = (("train", "policy"),)
SELF_RESUMING = (("data", "generate"),)
QUICK = (("train", "controller"), ("train", "configure-policy"))
EVAL = ("eval",)
LINK = ("link",)
KINDS = ("train lcb, train language-planner, train policy, train controller, train configure-policy, "
         "data generate, eval (with --json), link")
PLACEHOLDER = re.compile(r"\{([a-z_]+)\}")
RECIPES = Path(__file__).resolve().parent.parent / "recipes"   # the shipped ones, by name


def shipped_recipes() -> list[str]:
    return sorted(f.stem for f in RECIPES.glob("*.json"))


@dataclass
class Stage:
    """One `lcb` command of a recipe, resolved."""

    name: str
    """Unique within the recipe; names its record in recipe_state.json."""
    command: list[str]
    """The `lcb` arguments, placeholders filled."""
    template: list[str]
    """The same as the recipe writes it, placeholders kept: what recipe_state.json records, so the
    same recipe run from another checkout (another {checkpoints} path) is not taken for an edit."""

    @property
    def kind(self) -> tuple[str, ...]:
        if self.command[0] in ("eval", "link"):   # `lcb eval` takes options, no subcommand
            return (self.command[0],)
        return tuple(self.command[:2])

    def option(self, flag: str) -> str | None:
        """The value after `flag` in the command (its last occurrence), or None."""
        hits = [i for i, a in enumerate(self.command[:-1]) if a == flag]
        return self.command[hits[-1] + 1] if hits else None


def load_recipe(path: str | Path, out: str | Path, checkpoints: str | Path | None = None) -> list[Stage]:
    """The recipe's stages with `{out}` and `{checkpoints}` filled; errors name the bad stage."""
    if checkpoints is None:
        from lcb_ros.policy import DEFAULT_CHECKPOINT

        checkpoints = DEFAULT_CHECKPOINT.parent.parent
    values = {"out": str(Path(out)), "checkpoints": str(Path(checkpoints))}
    if not Path(path).suffix and (RECIPES / f"{path}.json").is_file():
        path = RECIPES / f"{path}.json"
    if not Path(path).is_file():
        raise ValueError(f"recipe {str(path)!r} is neither a file nor a shipped recipe's name {shipped_recipes()}")
    try:
        recipe = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"recipe {str(path)!r} cannot be read as JSON: {exc}") from None
    raw = recipe.get("stages") if isinstance(recipe, dict) else None
    if not isinstance(raw, list) or not raw:
        raise ValueError(f"recipe {str(path)!r} needs a non-empty list under 'stages'")
    stages, names = [], set()
    for i, entry in enumerate(raw):
        name = entry.get("name") if isinstance(entry, dict) else None
        if not isinstance(name, str) or not name or name in names:
            raise ValueError(f"stage {i} of {str(path)!r} needs a unique non-empty 'name', got {name!r}")
        command = _link_command(name, entry["link"]) if "link" in entry else entry.get("command")
        if not (isinstance(command, list) and command and all(isinstance(a, str) for a in command)):
            raise ValueError(f"stage {name!r} needs 'command' as a list of strings, got {command!r}")
        unknown = sorted({m for a in command for m in PLACEHOLDER.findall(a)} - set(values))
        if unknown:
            raise ValueError(f"stage {name!r} uses unknown placeholders {unknown}; known: {sorted(values)}")
        stage = Stage(name, [PLACEHOLDER.sub(lambda m: values[m.group(1)], a) for a in command], command)
        if stage.kind not in TRAINING + POLICY_TRAINING + SELF_RESUMING + QUICK + (EVAL, LINK):
            raise ValueError(f"stage {name!r}: {' '.join(command[:2])!r} cannot be resumed by a recipe; "
                             f"stages are {KINDS}")
        if stage.kind in TRAINING + POLICY_TRAINING and (stage.option("--out") is None
                                                         or stage.option("--steps") is None):
            raise ValueError(f"stage {name!r} must give --out and --steps, so a rerun can tell how far it got")
        if stage.kind in TRAINING + POLICY_TRAINING and stage.option("--max-minutes") is not None:
            raise ValueError(f"stage {name!r} gives --max-minutes {stage.option('--max-minutes')}: a time cap "
                             f"anneals the schedule by the machine's speed, so another machine would train "
                             f"another model; give the steps alone")
        if stage.kind == EVAL and (stage.option("--json") is None or "--ros" in command):
            raise ValueError(f"stage {name!r}: an eval stage needs --json (and no --ros), so a rerun can tell "
                             f"how far it got")
        names.add(name)
        stages.append(stage)
    return stages


def _link_command(name: str, link) -> list[str]:
    """A link stage as the command recipe_state.json keeps: ["link", DIR, "part=target", ...]."""
    parts = link.get("parts") if isinstance(link, dict) else None
    if not (isinstance(link, dict) and isinstance(link.get("dir"), str) and isinstance(parts, dict) and parts
            and all(isinstance(k, str) and "/" not in k and isinstance(v, str) for k, v in parts.items())):
        raise ValueError(f"stage {name!r}: 'link' needs {{'dir': str, 'parts': {{name: path}}}}, got {link!r}")
    return ["link", link["dir"], *(f"{k}={v}" for k, v in sorted(parts.items()))]


def make_links(command: list[str]) -> None:
    """DIR/part -> target for each part; a part already there must be that link (nothing is replaced)."""
    directory = Path(command[1])
    directory.mkdir(parents=True, exist_ok=True)
    for pair in command[2:]:
        part, target = pair.split("=", 1)
        link, target = directory / part, Path(target).resolve()
        if link.is_symlink() and link.resolve() == target:
            continue
        if link.exists() or link.is_symlink():
            raise ValueError(f"{link} is already there and is not a link to {target}: remove it to go on")
        link.symlink_to(target, target_is_directory=True)


def training_progress(stage: Stage) -> tuple[int, bool]:
    """(optimiser steps saved, finished?) of a training stage. Finished is the run's own mark, set by
    its last save after the closing refit (also when --max-minutes ended it early); runs saved
    before that mark existed count as finished once they saved their --steps."""
    out = Path(stage.option("--out"))
    state = out / "train_state" / "state.json"
    steps = int(json.loads(state.read_text())["step"]) if state.is_file() else 0
    info = out / "planner" / "training.json"
    mark = json.loads(info.read_text()).get("finished") if info.is_file() else None
    return steps, bool(mark) if mark is not None else steps >= int(stage.option("--steps"))


def plan(stages: list[Stage]) -> list[tuple[Stage, str, list[str]]]:
    """(stage, what a run does with it, the arguments it would run) for each stage, in order."""
    out = []
    for stage in stages:
        if stage.kind in SELF_RESUMING:
            out.append((stage, "run (resumes its own episodes)", stage.command))
            continue
        if stage.kind in QUICK:
            out.append((stage, "run (seconds; the same weights from the same input)", stage.command))
            continue
        if stage.kind in POLICY_TRAINING:
            summary = Path(stage.option("--out")) / "summary.json"
            if summary.is_file():
                out.append((stage, f"done ({summary} written)", []))
            else:
                out.append((stage, f"run {stage.option('--steps')} steps from the start", stage.command))
            continue
        if stage.kind == LINK:
            out.append((stage, f"link {len(stage.command) - 2} parts into {stage.command[1]}", stage.command))
            continue
        if stage.kind == EVAL:
            results = Path(stage.option("--json"))
            if results.is_file():
                out.append((stage, f"done ({results} written)", []))
            elif Path(f"{results}.episodes.jsonl").is_file():
                out.append((stage, "resume its kept episodes", [*stage.command, "--resume"]))
            else:
                out.append((stage, "run", stage.command))
            continue
        (done, finished), total = training_progress(stage), int(stage.option("--steps"))
        if finished:
            out.append((stage, f"done ({done} of {total} steps)", []))
        elif done:
            out.append((stage, f"resume at step {done} of {total}", [*stage.command, "--resume"]))
        else:
            out.append((stage, f"run {total} steps", stage.command))
    return out


def _changes(old: list[str], new: list[str]) -> str:
    ops = difflib.SequenceMatcher(a=old, b=new, autojunk=False).get_opcodes()
    return ", ".join(f"{shlex.join(old[i1:i2]) or '(nothing)'} -> {shlex.join(new[j1:j2]) or '(nothing)'}"
                     for tag, i1, i2, j1, j2 in ops if tag != "equal")


def check_state(stages: list[Stage], state_path: Path) -> dict:
    """The kept commands, after refusing any stage whose command changed since it was first run."""
    kept = json.loads(state_path.read_text()) if state_path.is_file() else {}
    changed = {s.name: _changes(kept[s.name], s.template) for s in stages
               if s.name in kept and kept[s.name] != s.template}
    if changed:
        detail = "; ".join(f"{name}: {what}" for name, what in changed.items())
        raise ValueError(f"{state_path}: the recipe changed for stages {list(changed)} since they ran ({detail}). "
                         f"Use another --out, or remove those stages' outputs and their records.")
    return kept


def run_child(args: list[str], program: tuple[str, ...] = (sys.executable, "-m", "lcb_ros.cli"),
              pass_fds: tuple[int, ...] = ()) -> int:
    """`lcb ARGS` (PROGRAM ARGS) in the foreground; SIGTERM here is passed on, so a stopped recipe
    does not leave its training running. `pass_fds` stay open in the child (the recipe's lock)."""
    child = subprocess.Popen([*program, *args], pass_fds=pass_fds)
    previous = signal.signal(signal.SIGTERM, lambda *_: child.terminate())
    try:
        code = child.wait()
    except KeyboardInterrupt:   # the child got the same Ctrl-C: let it finish stopping
        code = child.wait()
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 128 - code if code < 0 else code   # killed by signal N: the shell's 128 + N


def hold_directory(out: Path):
    """An exclusive lock on OUT/recipe.lock for this process's life (the kernel drops it when the
    process ends, however it ends). Two runs of a recipe into one directory would train the same
    stage into the same checkpoint: the second is refused, naming the first's pid."""
    import fcntl

    handle = open(out / "recipe.lock", "a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        holder = handle.read().strip() or "?"
        handle.close()
        raise ValueError(f"another `lcb train recipe` (pid {holder}) is running in {str(out)!r}; "
                         f"wait for it, or stop it and run again") from None
    handle.seek(0)
    handle.truncate()
    handle.write(f"{os.getpid()}\n")
    handle.flush()
    return handle


def run_recipe(stages: list[Stage], out: str | Path, run=None, say=print) -> int:
    """Run what is left of the recipe; 0 when every stage is done, else the failed stage's code.
    `run(args) -> exit code` runs one stage (default: run_child, the stage inheriting the lock)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lock = hold_directory(out)
    # the stage inherits the lock: a stage left running by a killed recipe still holds it
    run = run or functools.partial(run_child, pass_fds=(lock.fileno(),))
    try:
        return _run_stages(stages, out, run, say)
    finally:
        lock.close()


def _run_stages(stages: list[Stage], out: Path, run, say) -> int:
    state_path = out / "recipe_state.json"
    kept = check_state(stages, state_path)
    for stage, action, args in plan(stages):
        say(f"[recipe] {stage.name}: {action}")
        if not args:
            continue
        kept[stage.name] = stage.template
        state_path.write_text(json.dumps(kept, indent=1) + "\n")
        if stage.kind == LINK:
            make_links(args)
            continue
        say(f"[recipe] lcb {shlex.join(args)}")
        code = run(args)
        if code != 0:
            say(f"[recipe] {stage.name} stopped with exit code {code}; run the same command to go on")
            return code
    say(f"[recipe] all {len(stages)} stages done in {out}")
    return 0


def cmd_recipe(args) -> int:
    try:
        stages = load_recipe(args.recipe, args.out)
        if args.dry_run:
            check_state(stages, Path(args.out) / "recipe_state.json")
            for stage, action, cmd in plan(stages):
                print(f"{stage.name}: {action}" + (f"\n  lcb {shlex.join(cmd)}" if cmd else ""))
            return 0
        return run_recipe(stages, args.out)
    except ValueError as exc:   # a bad recipe, or one changed since it ran
        print(f"lcb train recipe: {exc}", file=sys.stderr)
        return 2


def register_commands(train) -> None:
    p = train.add_parser("recipe", help="run a JSON chain of lcb commands (data, training runs), resumable "
                                        "across sessions: rerun the same command to go on",
                         description=__doc__.split("\n\n")[0])
    shipped = ", ".join(shipped_recipes())
    p.add_argument("recipe", help=f"a recipe JSON file, or the name of a shipped one ({shipped})")
    p.add_argument("--out", required=True, help="directory for every stage's outputs ({out} in the recipe)")
    p.add_argument("--dry-run", action="store_true", help="print each stage's state and command; run nothing")
    p.set_defaults(func=cmd_recipe)
