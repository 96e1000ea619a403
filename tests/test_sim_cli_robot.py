"""`lcb sim oracle` / `lcb data generate` / `lcb sim render` serve both robots with one interface."""
import json

from lcb_ros.cli import main


def test_oracle_robot_panda_writes_the_pushing_json_shape(tmp_path):
    out = tmp_path / "panda.json"
    assert main(["sim", "oracle", "--robot", "panda", "--task", "open_drawer", "--episodes", "1",
                 "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert set(result) == {"open_drawer"}
    assert set(result["open_drawer"]) >= {"episodes", "successes", "success_rate", "mean_steps"}
    assert result["open_drawer"]["episodes"] == 1


def test_oracle_pushing_rejects_unknown_family_listing_valid_ones(capsys):
    assert main(["sim", "oracle", "--family", "juggle", "--episodes", "1"]) == 2
    text = capsys.readouterr().out
    assert "'juggle'" in text and "block_to_block" in text


def test_generate_robot_panda_writes_a_panda_dataset(tmp_path):
    from sim_bridge.panda.dataset import PandaEpisodeDataset

    assert main(["data", "generate", "--robot", "panda", "--task", "open_drawer", "--episodes", "1",
                 "--workers", "1", "--static-size", "64", "--gripper-size", "32",
                 "--out", str(tmp_path / "ds")]) == 0
    ds = PandaEpisodeDataset(tmp_path / "ds")
    assert len(ds) == 1
    ep = ds[0]
    assert ep.actions.shape[1] == 7 and ep.rgb_static.shape[1:] == (64, 64, 3)
