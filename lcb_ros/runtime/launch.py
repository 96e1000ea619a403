"""`lcb launch`: the three nodes (and optionally the recorder) as separate processes, like
`ros2 launch lcb_ros lcb.launch.py`, with parameters from the shipped YAML files.

The same `system_specs` builds the process set for `lcb demo` and the multi-process tests, so what
is tested is what users launch.
"""
from __future__ import annotations

import time
from pathlib import Path

import yaml

from lcb_ros.runtime.paths import share_dirs
from lcb_ros.runtime.processes import ForwardSignals, NodeSpec, ProcessGroup, node_command

# executable -> the ROS node name it creates (the key of its section in a params file)
NODE_NAMES = {"sim_bridge_node": "sim_bridge", "policy_node": "policy", "planner_node": "planner",
              "recorder_node": "recorder"}
SYSTEM = ("sim_bridge_node", "policy_node", "planner_node")


BASE_PARAMS = "lcb.yaml"          # the asynchronous two-rate system (the paper's setting)
SYNC_PARAMS = "lcb_sync.yaml"     # loaded after it for synchronous comparisons


def params_files(sync: bool = False, config_dir: str | Path | None = None) -> list[Path]:
    """The shipped parameter files to load, in order (later files override earlier ones)."""
    if config_dir is not None:
        root = Path(config_dir)
        if not root.is_dir():
            raise ValueError(f"config dir {str(config_dir)!r} does not exist")
    else:
        dirs = share_dirs()
        root = dirs[0] / "config" if dirs else None
    names = [BASE_PARAMS] + ([SYNC_PARAMS] if sync else [])
    found = [root / n for n in names if root is not None and (root / n).is_file()]
    if sync and (root is None or not (root / SYNC_PARAMS).is_file()):
        raise ValueError(f"sync mode needs {SYNC_PARAMS} in {str(root)!r}")
    return found


def write_overrides(executable: str, assignments: list[str], out_dir: Path) -> Path:
    """A params file `/**/<node>: ros__parameters: {...}` holding NAME:=VALUE overrides.

    Why not `-p NAME:=VALUE`: rcl files `-p` under the `/**` wildcard, and a params file's
    node-specific section (`/**/policy:` in lcb.yaml) takes precedence over the wildcard, so `-p`
    would silently lose. The same node-specific key in a later file does win.
    """
    values = {}
    for a in assignments:
        name, sep, raw = a.partition(":=")
        if not sep or not name:
            raise ValueError(f"parameter assignment {a!r} must look like NAME:=VALUE")
        values[name] = yaml.safe_load(raw) if raw != "" else ""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{executable}.overrides.yaml"
    path.write_text(yaml.safe_dump({f"/**/{NODE_NAMES[executable]}": {"ros__parameters": values}}))
    return path


def parse_param_overrides(items: list[str]) -> dict[str, list[str]]:
    """['policy_node:latent_timeout:=2.0', ...] -> {'policy_node': ['latent_timeout:=2.0']}."""
    out: dict[str, list[str]] = {}
    for item in items:
        exe, sep, assignment = item.partition(":")
        if not sep or exe not in NODE_NAMES or ":=" not in assignment:
            raise ValueError(f"parameter override {item!r} must look like NODE:NAME:=VALUE with NODE in "
                             f"{sorted(NODE_NAMES)}")
        out.setdefault(exe, []).append(assignment)
    return out


def system_specs(executables=SYSTEM, params: dict[str, list[str]] | None = None, sim_time: bool = True,
                 record_dir: str | Path | None = None, config_dir: str | Path | None = None,
                 env: dict[str, str] | None = None, overrides_dir: str | Path | None = None,
                 sync: bool = False, python: str | None = None) -> list[NodeSpec]:
    """NodeSpecs for the given executables (+ recorder when record_dir is set).

    params: executable -> ['NAME:=VALUE', ...]; written to `overrides_dir` (default: a fresh
    temporary dir) and loaded after the shipped files.
    """
    import tempfile

    params = params or {}
    unknown = sorted(set(params) - set(NODE_NAMES))
    if unknown:
        raise ValueError(f"parameters for unknown executables {unknown}; expected {sorted(NODE_NAMES)}")
    out = Path(overrides_dir) if overrides_dir is not None else Path(tempfile.mkdtemp(prefix="lcb_params_"))
    exes = list(executables) + (["recorder_node"] if record_dir is not None else [])
    shipped = params_files(sync, config_dir)
    specs = []
    for exe in exes:
        assignments = [f"use_sim_time:={'true' if sim_time else 'false'}"]
        if exe == "recorder_node":
            assignments.append(f"out_dir:={Path(record_dir).expanduser().resolve()}")
        assignments += params.get(exe, [])
        ros_args = []
        for path in [*shipped, write_overrides(exe, assignments, out)]:
            ros_args += ["--params-file", str(path)]
        specs.append(NodeSpec(exe, node_command(exe, ros_args, python=python), env=dict(env or {})))
    return specs


def launch(record_dir=None, sim_time=True, config_dir=None, log_dir=None, params=(), sync=False) -> int:
    """Run until Ctrl-C / SIGTERM (then stop every node) or until every node has exited."""
    try:
        specs = system_specs(params=parse_param_overrides(list(params)), sim_time=sim_time,
                             record_dir=record_dir, config_dir=config_dir, sync=sync)
    except ValueError as exc:
        print(f"lcb launch: {exc}")
        return 2
    group = ProcessGroup(specs, log_dir=log_dir)
    for spec in specs:
        print(f"lcb launch: {spec.name}: {' '.join(spec.argv)}", flush=True)
    failed = False
    with ForwardSignals() as signals:
        group.start()
        reported: set[str] = set()
        while signals.requested is None and group.running():
            time.sleep(0.2)
            for name, code in group.exit_codes().items():
                if code is not None and name not in reported:
                    reported.add(name)
                    failed |= code != 0
                    # like ros2 launch: one node ending does not take the others down
                    print(f"lcb launch: {name} exited with code {code}", flush=True)
        codes = group.stop()
    for name, code in codes.items():
        if name not in reported:
            print(f"lcb launch: {name} stopped (code {code})", flush=True)
    return 1 if failed else 0
