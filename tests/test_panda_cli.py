"""Panda CLI: the oracle's JSON shape, bad task names, render output, import-light registration."""
import json
import subprocess
import sys

from lcb_ros.cli import main


def test_oracle_writes_the_pushing_oracle_json_shape(tmp_path):
    out = tmp_path / "oracle.json"
    assert main(["sim", "panda-oracle", "--task", "turn_on_led,close_drawer", "--episodes", "1", "--json", str(out)]) == 0
    results = json.loads(out.read_text())
    assert list(results) == ["turn_on_led", "close_drawer"]
    for r in results.values():
        assert set(r) == {"episodes", "successes", "success_rate", "mean_steps"} and r["episodes"] == 1
        assert r["success_rate"] == r["successes"] / r["episodes"]


def test_unknown_task_is_a_clear_error(capsys):
    assert main(["sim", "panda-oracle", "--task", "juggle", "--episodes", "1"]) == 2
    assert "'juggle'" in capsys.readouterr().out


def test_render_writes_a_png(tmp_path):
    out = tmp_path / "led.png"
    assert main(["sim", "panda-render", "--task", "turn_on_led", "--seed", "0", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000


def test_registration_imports_nothing_heavy():
    code = ("import sys, argparse; import sim_bridge.panda.cli as c; "
            "p = argparse.ArgumentParser(); top = p.add_subparsers(); "
            "g = {n: top.add_parser(n).add_subparsers() for n in ('sim', 'data')}; c.register(top, g); "
            "print(sorted(m for m in ('pybullet', 'torch', 'rclpy', 'numpy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
