"""`lcb eval`'s loop: seeded, deterministic, independent of workers; methods never fall back."""
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from lcb_ros.evaluation.conditioners import Plan
from lcb_ros.evaluation.evaluate import check_checkpoint, evaluate
from lcb_ros.evaluation.journal import journal_path
from lcb_ros.evaluation.loop import EvalConfig, episode_specs, run_episode
from lcb_ros.evaluation.paraphrase import PARAPHRASE_FILE, paraphrase_request, paraphrase_templates
from lcb_ros.policy.configuration_policy import PolicyConfig
from lcb_ros.policy.modeling_policy import PolicyModel

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    """A real (untrained) policy checkpoint in the text encoder's 384-d space."""
    root = tmp_path_factory.mktemp("ckpt")
    torch.manual_seed(0)
    PolicyModel(PolicyConfig.tiny(latent_dim=384)).save_pretrained(root / "policy")
    return root


def _short(**kw):
    base = dict(families=("block_to_block", "separate"), episodes=2, max_steps=6, workers=1)
    base.update(kw)
    return EvalConfig(**base)


def test_seeds_depend_only_on_family_and_index():
    a, b = _short(episodes=3), _short(episodes=3, workers=2)
    assert episode_specs(a) == episode_specs(b)
    seeds = [s for _, s in episode_specs(a)]
    assert len(set(seeds)) == len(seeds)
    assert EvalConfig(families=("separate",), episodes=1).seed_for("separate", 0) == \
        _short().seed_for("separate", 0)


def test_family_lists_expand_groups_and_name_a_bad_family():
    import argparse

    from lcb_ros.cli_eval import _families
    from sim_bridge import constants as C

    assert _families("lt5") == tuple(C.LT5) and _families("all") == tuple(C.FAMILIES)
    assert _families("lt5,reasoning") == tuple(C.LT5) + ("reasoning",)
    assert _families("separate, lt5") == ("separate",) + tuple(f for f in C.LT5 if f != "separate")
    with pytest.raises(argparse.ArgumentTypeError, match="unknown family 'juggle'"):
        _families("lt5,juggle")
    with pytest.raises(argparse.ArgumentTypeError, match="no family"):
        _families(" , ")


def test_same_episodes_across_runs_and_workers(tiny_checkpoint):
    said_one, said_two = [], []
    one = evaluate(_short(), ["oracle-language"], tiny_checkpoint, progress=said_one.append)
    again = evaluate(_short(), ["oracle-language"], tiny_checkpoint, progress=lambda _: None)
    two = evaluate(_short(workers=2), ["oracle-language"], tiny_checkpoint, progress=said_two.append)
    assert one["episodes"] == again["episodes"] == two["episodes"]
    # progress while the episodes run, in process and from the workers' streamed outcomes
    solved = sum(e["success"] for e in one["episodes"]["oracle-language"])
    assert [m.split(" episodes")[0] for m in said_one if " episodes, " in m] == [
        f"oracle-language: {k}/4" for k in (1, 2, 3, 4)]
    for said in (said_one, said_two):   # the workers' count is read every 2 s: how many it says varies
        counts = [int(m.split(": ")[1].split("/")[0]) for m in said if " episodes, " in m]
        assert counts == sorted(set(counts)) and counts[-1] == 4
        assert [m for m in said if " episodes, " in m][-1].startswith(f"oracle-language: 4/4 episodes, {solved} solved")
    assert [e["family"] for e in one["episodes"]["oracle-language"]] == ["block_to_block"] * 2 + ["separate"] * 2
    assert one["oracle-language"]["block_to_block"]["episodes"] == 2
    assert json.loads(json.dumps(one))  # the results are plain JSON
    assert "cores" in one["machine"] and "torch" in one["machine"]   # which host's float kernels ran


@pytest.mark.parametrize("method,part", [("lcb", "planner"), ("finetuned-llm", "language_planner")])
def test_method_without_its_checkpoint_fails_instead_of_falling_back(tiny_checkpoint, method, part):
    with pytest.raises(FileNotFoundError, match=f"{part}/config.json"):
        check_checkpoint(method, tiny_checkpoint)


class _CountingConditioner:
    """Returns a distinct latent per plan so we can see which one the policy used."""
    every_step = False

    def __init__(self):
        self.calls = []

    def reset(self, task_info, request, scene=""):
        pass

    def plan(self, obs, request):
        self.calls.append(obs.step)
        return Plan(np.full(384, float(len(self.calls)), np.float32), f"plan {len(self.calls)}")


class _RecordingRunner:
    def __init__(self):
        self.seen = []

    def reset(self):
        pass

    def act(self, obs, latent, age):
        from lcb_ros.policy.runner import ActResult
        self.seen.append((None if latent is None else float(latent[0]), age))
        return ActResult(np.zeros(2, np.float32), latent is None, "ok")


@pytest.mark.parametrize("sync", [False, True])
def test_replan_period_and_latent_delay(sync):
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    env = PushingEnv(PushingEnvConfig(num_blocks=4, max_steps=12, render=False))
    try:
        cond, runner = _CountingConditioner(), _RecordingRunner()
        cfg = EvalConfig(families=("block_to_block",), episodes=1, max_steps=12, replan_every=5,
                         sync=sync, planner_delay_steps=2)
        out = run_episode(env, cond, runner, "block_to_block", 7, cfg)
    finally:
        env.close()
    assert cond.calls == [0, 5, 10] and out.plans == 3
    used = [s[0] for s in runner.seen]
    if sync:   # the policy waits: each new latent is used on the step it was planned for
        assert used[:6] == [1, 1, 1, 1, 1, 2]
        assert runner.seen[7][1] == pytest.approx(0.2)  # age in sim seconds at 10 Hz
    else:      # async: no latent until it arrives, then the old one until the next arrives
        assert used[:8] == [None, None, 1, 1, 1, 1, 1, 2]
        assert runner.seen[2][1] == pytest.approx(0.2)
    assert out.held_steps == (0 if sync else 2)
    assert (out.subgoals_done, out.subgoals, out.blocks_stranded) == (0, 1, 0)  # a held policy pushed nothing
    # each plan is traced at the step it was asked, with what it said
    assert out.plan_trace == [[0, 0, 0], [5, 0, 1], [10, 0, 2]]
    assert [out.planner_texts[i] for _, _, i in out.plan_trace] == ["plan 1", "plan 2", "plan 3"]


class _GoalReachedRunner(_RecordingRunner):
    """Acts; its goal head 'sees the block at the goal' at the listed steps."""

    def __init__(self, reached_at):
        super().__init__()
        self.reached_at = set(reached_at)

    def act(self, obs, latent, age):
        from lcb_ros.policy.runner import ActResult
        t = len(self.seen)
        self.seen.append(latent)
        return ActResult(np.zeros(2, np.float32), False, "ok", t in self.reached_at)


@pytest.mark.parametrize("replan_on_goal", [False, True])
def test_a_goal_reached_asks_the_planner_on_the_next_step_once_per_arrival(replan_on_goal):
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    env = PushingEnv(PushingEnvConfig(num_blocks=4, max_steps=30, render=False))
    try:
        cond = _CountingConditioner()
        # reached from step 3 to 6 (one arrival, however long it stays), again at 14
        runner = _GoalReachedRunner([3, 4, 5, 6, 14])
        cfg = EvalConfig(families=("block_to_block",), episodes=1, max_steps=30, replan_every=10,
                         replan_on_goal=replan_on_goal)
        run_episode(env, cond, runner, "block_to_block", 7, cfg)
    finally:
        env.close()
    assert cond.calls == ([0, 4, 10, 15, 20] if replan_on_goal else [0, 10, 20])


class _CountingEncoder:
    def __init__(self):
        self.texts = []

    def encode_one(self, text):
        self.texts.append(text)
        return np.full(384, float(len(self.texts)), np.float32)


@pytest.mark.parametrize("rate", ["step", "replan"])
def test_oracle_at_the_planner_rate_reads_the_true_sub_goal_only_when_a_planner_would(rate, tiny_checkpoint):
    from lcb_ros.evaluation.evaluate import build_conditioner
    from lcb_ros.evaluation.report import markdown
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    cfg = EvalConfig(families=("block_to_block",), episodes=1, max_steps=12, replan_every=5,
                     planner_delay_steps=2, oracle_rate=rate)
    encoder, runner = _CountingEncoder(), _RecordingRunner()
    oracle = build_conditioner("oracle-language", tiny_checkpoint, encoder, oracle_rate=cfg.oracle_rate)
    env = PushingEnv(PushingEnvConfig(num_blocks=4, max_steps=12, render=False))
    try:
        out = run_episode(env, oracle, runner, "block_to_block", 7, cfg)
        truth = env.task_info.low_level_instructions
    finally:
        env.close()
    used = [s[0] for s in runner.seen]
    if rate == "step":   # privileged: a fresh reading on every step, no delay
        assert out.plans == 12 and used == [float(i) for i in range(1, 13)] and out.plan_trace == []
    else:                # a perfect planner: read at steps 0, 5, 10 and delivered 2 steps later
        assert out.plans == 3 and used == [None, None, 1, 1, 1, 1, 1, 2, 2, 2, 2, 2]
        assert [row[0] for row in out.plan_trace] == [0, 5, 10]
    assert set(encoder.texts) <= set(truth)
    results = {"oracle-language": {"block_to_block": {"episodes": 1, "successes": 0, "success_rate": 0.0,
                                                      "ci95": [0.0, 0.79]}}, "config": {"oracle_rate": rate, "replan_every": 5}}
    assert ("oracle instruction every 5 steps" in markdown(results)) == (rate == "replan")


def test_a_bad_oracle_rate_is_named():
    with pytest.raises(ValueError, match="'sometimes'"):
        EvalConfig(families=("block_to_block",), oracle_rate="sometimes")


def test_paraphrase_split_is_held_out_and_fills_every_family():
    from sim_bridge import constants as C
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    templates = paraphrase_templates()
    assert sum(len(v) for v in templates.values()) >= 100
    assert set(templates) == set(C.FAMILIES)
    env = PushingEnv(PushingEnvConfig(render=False))
    try:
        for fam in C.FAMILIES:
            env.reset(seed=3, family=fam)
            text = paraphrase_request(env.task_info, 3)
            assert "{" not in text and text != env.task_info.instruction
            assert paraphrase_request(env.task_info, 3) == text
    finally:
        env.close()
    # Never used for training: no module outside evaluation names the file.
    name = PARAPHRASE_FILE.name
    users = [p for p in REPO.glob("**/*.py") if name in p.read_text(errors="ignore")
             and "evaluation" not in p.parts and "tests" not in p.parts]
    assert users == []


def test_the_planner_mode_reaches_the_lcb_planner(tmp_path, monkeypatch):
    from dataclasses import asdict

    import lcb_ros.planner
    from lcb_ros.evaluation.evaluate import build_conditioner

    modes = []

    class _Planner:
        config = SimpleNamespace(sort_previous_step=True)

        def plan(self, image, conversation, mode):
            modes.append(mode)
            return type("R", (), {"z_act": np.zeros(384, np.float32), "text": "Sure, I will go <ACT>"})()

    monkeypatch.setattr(lcb_ros.planner.Planner, "from_pretrained", classmethod(lambda cls, d: _Planner()))
    for part in ("policy", "planner"):
        (tmp_path / part).mkdir()
        (tmp_path / part / "config.json").write_text("{}")
    cfg = EvalConfig(**asdict(_short(planner_mode="full")))  # as a worker rebuilds it from JSON
    conditioner = build_conditioner("lcb", tmp_path, None, cfg.planner_mode)
    conditioner.reset(type("T", (), {"family": "block_to_block"})(), "push the red moon to the blue cube")
    conditioner.plan(type("O", (), {"rgb": np.zeros((180, 320, 3), np.uint8)})(), "push the red moon to the blue cube")
    assert modes == ["full"]
    with pytest.raises(ValueError, match="'long'"):
        _short(planner_mode="long")


def test_language_baseline_gets_the_user_turn_lcb_gets():
    """The fine-tuned language planner is asked as LCB's planner is (and as both were trained):
    a question for a basic task; the request plus the previous step, its own last instruction, for
    a reasoning task."""
    from lcb_ros.chat_data import request_message
    from lcb_ros.evaluation.text_writers import LanguagePlannerWriter

    class RecordingPlanner:
        config = SimpleNamespace(sort_previous_step=True)

        def __init__(self):
            self.asked = []

        def plan(self, image, conversation, mode):
            self.asked.append(conversation[-1]["content"])
            return SimpleNamespace(text="push the red moon to the red pentagon.")

    obs = SimpleNamespace(rgb=np.zeros((180, 320, 3), np.uint8))
    writer = LanguagePlannerWriter(RecordingPlanner())
    request = "There is a block that is closest to the top left corner. Push that block to the other block of the same color"
    writer.reset(SimpleNamespace(family="reasoning"))
    assert writer.write(obs, request) == "push the red moon to the red pentagon"
    writer.write(obs, request)
    writer.reset(SimpleNamespace(family="block_to_block"))
    writer.write(obs, "push the red moon to the blue cube")
    first, later, basic = writer.planner.asked
    assert first == request_message("reasoning", request)
    assert later == first + " The previous step was: push the red moon to the red pentagon."
    assert basic == request_message("block_to_block", "push the red moon to the blue cube") == \
        "Can you push the red moon to the blue cube?"


@pytest.mark.parametrize("sort_previous_step", [True, False])
def test_lcb_asks_a_sort_replan_with_the_previous_step_only_if_its_planner_was_trained_so(sort_previous_step):
    from lcb_ros.chat_data import long_horizon_user_message
    from lcb_ros.evaluation.conditioners import LCBConditioner

    asked = []

    class _Planner:
        config = SimpleNamespace(sort_previous_step=sort_previous_step)

        def plan(self, image, conversation, mode):
            asked.append(conversation[-1]["content"])
            return SimpleNamespace(z_act=np.zeros(384, np.float32), text="So I will push the red moon to the top left corner<ACT>")

    lcb, request = LCBConditioner(_Planner(), "full"), "sort the blocks by color into corners"
    lcb.reset(SimpleNamespace(family="sort"), request)
    obs = SimpleNamespace(rgb=np.zeros((180, 320, 3), np.uint8))
    lcb.plan(obs, request)
    lcb.plan(obs, request)
    first = long_horizon_user_message(request, None)
    assert asked == [first, first + " The previous step was: push the red moon to the top left corner."
                     if sort_previous_step else first]


def test_frozen_llm_writer_reuses_its_few_shot_prefix_and_writes_what_generate_writes(tmp_path):
    """The few-shot turns are prefilled once; each instruction is the greedy reply `generate`
    gives for the whole prompt, and the cache is cut back to the prefix after every call."""
    from conftest_planner import make_tiny_llm_dir
    from lcb_ros.evaluation.text_writers import FewShotInstructionWriter

    writer = FewShotInstructionWriter(llm=make_tiny_llm_dir(tmp_path / "llm"), max_new_tokens=8)
    requests = [("the red moon is at the top right", "Push the red moon to the top left corner."),
                ("the blue cube is at the center", "Separate the blue cube from the green star."),
                ("the red moon is at the top right", "Push the red moon to the top left corner.")]
    written = []
    for scene, request in requests:
        writer.reset(None, scene)
        written.append(writer.write(None, request))
        prefix_ids, cache = writer._prefix
        assert cache.get_seq_length() == len(prefix_ids)
        ids = writer.prompt_ids(scene, request)
        with torch.no_grad():
            out = writer.model.generate(torch.tensor([ids]), attention_mask=torch.ones(1, len(ids), dtype=torch.long),
                                        max_new_tokens=8, do_sample=False, pad_token_id=2)
        reply = writer.tokenizer.decode(out[0, len(ids):], skip_special_tokens=True)
        assert written[-1] == (reply.strip().splitlines()[0].strip(" .") if reply.strip() else "")
    assert written[0] == written[2]
    assert len(prefix_ids) > len(writer.prompt_ids(*requests[0])) // 2   # most of the prompt is reused
    # a chat template that renders the fixed turns otherwise before a new turn: no reuse, same reply
    writer._prefix = (prefix_ids[:-1] + [prefix_ids[-1] + 1], cache)
    writer.reset(None, requests[0][0])
    assert writer.write(None, requests[0][1]) == written[0]
    assert cache.get_seq_length() == len(prefix_ids)


def test_a_failing_worker_stops_the_method_with_an_error_naming_it(tmp_path):
    from lcb_ros.evaluation.evaluate import _run_workers
    from lcb_ros.evaluation.workers import ProgressReport

    cfg = _short(workers=2)
    with pytest.raises(RuntimeError, match="evaluation for 'oracle-language': worker . exited with 1"):
        _run_workers(cfg, "oracle-language", tmp_path / "no_checkpoint", episode_specs(cfg),
                     ProgressReport("oracle-language", 4, lambda _: None))


def test_replan_on_goal_with_a_policy_that_never_says_it_is_refused_naming_the_field(tiny_checkpoint):
    from lcb_ros.evaluation.evaluate import run_specs

    with pytest.raises(ValueError, match="goal_reached_radius"):
        run_specs(_short(replan_on_goal=True), "oracle-language", tiny_checkpoint, [("separate", 1)])


def test_a_stopped_run_resumed_gives_the_results_of_one_that_was_not(tiny_checkpoint, tmp_path):
    at = journal_path(tmp_path / "results.json")
    assert at.name == "results.json.episodes.jsonl"
    whole = evaluate(_short(), ["oracle-language"], tiny_checkpoint, progress=lambda _: None, journal_at=at)
    lines = at.read_text().splitlines()
    assert json.loads(lines[0])["config"]["max_steps"] == 6 and len(lines) == 1 + 4
    # the stop: two episodes finished, the third cut off while its line was being written
    at.write_text("\n".join(lines[:3]) + "\n" + lines[3][:25])
    said = []
    resumed = evaluate(_short(workers=2), ["oracle-language"], tiny_checkpoint, progress=said.append,
                       journal_at=at, resume=True)
    assert resumed["episodes"] == whole["episodes"]
    assert resumed["oracle-language"]["block_to_block"] == whole["oracle-language"]["block_to_block"]
    assert resumed["oracle-language"]["throughput"]["episodes_kept_from_a_stopped_run"] == 2
    assert "oracle-language: 2 of 4 episodes kept from the stopped run, 2 to run" in said
    assert [m for m in said if " episodes, " in m][-1].startswith("oracle-language: 2/2 episodes")
    rows = [json.loads(x) for x in at.read_text().splitlines()[1:]]   # the workers' rows were kept too
    assert sorted((r["family"], r["seed"]) for r in rows) == sorted(
        (e["family"], e["seed"]) for e in whole["episodes"]["oracle-language"])
