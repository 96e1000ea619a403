"""Machine info, git commit and result saving shared by the sim_* benchmarks."""
from __future__ import annotations

import json
import os
import platform
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def machine_info() -> dict:
    import pybullet

    from lcb_ros.host_info import cpu_model

    return {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "pybullet_api": pybullet.getAPIVersion()}


def git_commit() -> str:
    # only the pushing simulator's own files count (sim_bridge/panda and node.py are others')
    from lcb_ros.host_info import git_commit as commit_of

    return commit_of(["sim_bridge", ":!sim_bridge/panda", ":!sim_bridge/node.py", "benchmarks/sim_oracle.py",
                      "benchmarks/sim_speed.py"], Path(__file__).resolve().parent)


def save(name: str, payload: dict, markdown: str) -> tuple[Path, Path]:
    RESULTS.mkdir(parents=True, exist_ok=True)
    payload = {"benchmark": name, "commit": git_commit(), "machine": machine_info(), **payload}
    jpath, mpath = RESULTS / f"{name}.json", RESULTS / f"{name}.md"
    jpath.write_text(json.dumps(payload, indent=1))
    head = f"# {name}\n\ncommit `{payload['commit']}` · {payload['machine']['cpu']} × {payload['machine']['cores']}\n\n"
    mpath.write_text(head + markdown + "\n")
    return jpath, mpath
