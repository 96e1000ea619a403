"""The three nodes together in one process, in sim time, with tiny models.

Async: the planner re-plans every N steps, the policy answers every observation with the newest
latent and holds before the first one. Fault: with the planner gone the policy holds once the
latent is older than latent_timeout, and resumes when a planner comes back. Sync: in lockstep the
latent of every k-th step is planned from that very step's image and every step gets an action.
"""
import numpy as np
import pytest

import nodes_support as ns
from lcb_msgs_py import codecs, latent, status, topics
from lcb_ros.nodes.planner_node import PlannerNode
from lcb_ros.nodes.policy_node import PolicyNode
from sim_bridge.node import CONTROL_PERIOD_NS, SimBridgeNode


@pytest.fixture(scope="module")
def planner(tmp_path_factory):
    return ns.tiny_planner(tmp_path_factory.mktemp("tiny_llm"))


@pytest.fixture
def graph():
    g = ns.Graph()
    yield g
    g.close()


class Recorder:
    """Probe subscriptions: what each topic carried, in arrival order."""

    def __init__(self, graph):
        self.probe = graph.probe("recorder_probe")
        self.obs, self.actions, self.latents, self.statuses, self.diagnostics = [], [], [], [], {}
        self.newest_obs_at_action, self.latents_at_action = [], []
        sub = lambda t, cb: self.probe.create_subscription(t.msg_class(), t.name, cb, topics.qos_for(t))  # noqa
        sub(topics.IMAGE, lambda m: self.obs.append(codecs.stamp_to_ns(m.header.stamp)))
        sub(topics.ACTION, self.on_action)
        sub(topics.LATENT, lambda m: self.latents.append(latent.latent_from_msg(m)))
        sub(topics.TASK_STATUS, lambda m: self.statuses.append(status.status_from_msg(m)))
        sub(topics.DIAGNOSTICS, lambda m: self.diagnostics.update({s.name: s for s in m.status}))

    def on_action(self, msg):
        self.actions.append((codecs.stamp_to_ns(msg.header.stamp), codecs.action_from_msg(msg)))
        self.newest_obs_at_action.append(self.obs[-1] if self.obs else None)
        self.latents_at_action.append(len(self.latents))

    def step(self):
        return self.statuses[-1][0].step if self.statuses else -1

    def step_of(self, stamp):
        return {s: st.step for st, s in self.statuses}[stamp]


def sim_time(**extra):
    return ns.params(use_sim_time=True, **ns.SMALL_CAMERA, **extra)


def test_async_pipeline_replans_every_n_steps_and_answers_the_newest_observation(graph, planner):
    rec = Recorder(graph)
    policy = graph.add(PolicyNode, ns.tiny_runner(), overrides=sim_time(latent_timeout=10.0))
    graph.add(PlannerNode, planner, overrides=sim_time(replan_every=20))
    graph.add(SimBridgeNode, overrides=sim_time(num_blocks=4, real_time_factor=2.0, max_steps=200))
    assert graph.spin_until(lambda: rec.step() >= 65, timeout=60)
    graph.spin_for(0.3)

    # planner: one latent per 20 steps, planned from an image at or just after the multiple
    latent_steps = [rec.step_of(lat.stamp_ns) for lat in rec.latents]
    assert [s // 20 for s in latent_steps] == [0, 1, 2, 3]
    assert all(s % 20 <= 5 for s in latent_steps), latent_steps
    assert [lat.seq for lat in rec.latents] == [0, 1, 2, 3]
    # policy: one action per observation, each answering an observation that was published,
    # almost always the newest one seen at that moment
    stamps = [s for s, _ in rec.actions]
    assert len(stamps) == len(set(stamps)) and set(stamps) <= set(rec.obs)
    assert len(stamps) >= 0.9 * len(rec.obs)
    newest = sum(s == n for s, n in zip(stamps, rec.newest_obs_at_action))
    assert newest >= 0.9 * len(stamps)
    # holds (zero motion) before the first latent, model actions after it
    before = [a for (_, a), n in zip(rec.actions, rec.latents_at_action) if n == 0]
    after = [a for (_, a), n in zip(rec.actions, rec.latents_at_action) if n >= 2]
    assert before and all(np.all(a == 0) for a in before)
    assert after and any(np.any(a != 0) for a in after)
    # the policy holds until *it* has the first latent; the recorder may get that latent a moment
    # before or after the policy does, so the holds lie between the two counts
    zero_until_second = [a for (_, a), n in zip(rec.actions, rec.latents_at_action) if n <= 1 and np.all(a == 0)]
    assert len(before) <= policy.holds["no_latent"] <= len(zero_until_second)
    # diagnostics from all three, with the policy's latent age in sim time
    assert graph.spin_until(lambda: {"lcb_ros/policy", "lcb_ros/planner", "lcb_ros/sim_bridge"}
                            <= set(rec.diagnostics), timeout=5)
    age = float({kv.key: kv.value for kv in rec.diagnostics["lcb_ros/policy"].values}["latent_age_s"])
    assert 0.0 <= age <= 2.5  # re-planned every 2 s of sim time (+ planning delay)


def test_policy_holds_when_the_planner_dies_and_resumes_when_it_returns(graph, planner):
    rec = Recorder(graph)
    timeout_s = 1.0
    policy = graph.add(PolicyNode, ns.tiny_runner(latent_timeout=timeout_s),
                       overrides=sim_time(latent_timeout=timeout_s))
    first = graph.add(PlannerNode, planner, overrides=sim_time(replan_every=200))
    graph.add(SimBridgeNode, overrides=sim_time(num_blocks=4, real_time_factor=2.0, max_steps=200))
    assert graph.spin_until(lambda: rec.latents and policy.last_reason == "ok", timeout=30)
    graph.remove(first)
    n_removed = len(rec.actions)
    last_latent = rec.latents[-1].stamp_ns
    assert graph.spin_until(lambda: policy.last_reason == "stale_latent", timeout=30)
    graph.spin_for(0.3)
    since = rec.actions[n_removed:]
    first_hold = next(i for i, (_, a) in enumerate(since) if np.all(a == 0))
    assert all(np.all(a == 0) for _, a in since[first_hold:])
    # holds start once the latent is older than the timeout, not before (one step of slack)
    age_at_first_hold = since[first_hold][0] - last_latent
    assert timeout_s * 1e9 - CONTROL_PERIOD_NS <= age_at_first_hold <= timeout_s * 1e9 + 2 * CONTROL_PERIOD_NS
    assert policy.holds["stale_latent"] >= 1
    assert graph.spin_until(lambda: "holding: stale_latent" in getattr(
        rec.diagnostics.get("lcb_ros/policy"), "message", ""), timeout=5)
    # a restarted planner (same instruction from the latched topic) brings the policy back
    graph.add(PlannerNode, planner, overrides=sim_time(replan_every=200))
    assert graph.spin_until(lambda: policy.last_reason == "ok", timeout=30)
    assert rec.latents[-1].seq == 0 and rec.latents[-1].stamp_ns > last_latent


def test_sync_mode_plans_from_every_kth_observation_and_acts_on_every_step(graph, planner):
    k = 5
    rec = Recorder(graph)
    policy = graph.add(PolicyNode, ns.tiny_runner(), overrides=sim_time(sync_every=k))
    graph.add(PlannerNode, planner, overrides=sim_time(replan_every=k))
    sim = graph.add(SimBridgeNode, overrides=sim_time(num_blocks=4, lockstep=True, max_steps=200))
    assert graph.spin_until(lambda: rec.step() >= 3 * k + 1, timeout=60)
    graph.spin_for(0.2)
    steps = {st.step: s for st, s in rec.statuses}
    # each k-th step's latent was planned from exactly that observation
    assert [lat.stamp_ns for lat in rec.latents[:4]] == [steps[i * k] for i in range(4)]
    # one action per step, in order, for every step the sim took
    acted = [s for s, _ in rec.actions]
    assert acted[:3 * k + 1] == [steps[i] for i in range(3 * k + 1)]
    assert sim.counts["missed_actions"] == 0 and sim.counts["late_actions"] == 0
    assert policy.counts["sync_waits"] >= 1 and policy.holds["no_latent"] == 0


def test_bad_parameters_name_the_value(graph):
    with pytest.raises(ValueError, match="-2.0"):
        graph.add(PolicyNode, ns.tiny_runner(), overrides=ns.params(rate_hz=-2.0))
    with pytest.raises(ValueError, match="'fast'"):
        graph.add(PolicyNode, ns.tiny_runner(), overrides=ns.params(latent_timeout="fast"))
    with pytest.raises(ValueError, match="'juggle'"):
        graph.add(SimBridgeNode, overrides=ns.params(family="juggle"))


@pytest.mark.parametrize("replan_on_goal", [True, False])
def test_a_goal_reached_is_sent_once_per_arrival_and_the_planner_plans_again_on_it(graph, planner, replan_on_goal):
    rec = Recorder(graph)
    events = []
    rec.probe.create_subscription(topics.GOAL_REACHED.msg_class(), topics.GOAL_REACHED.name,
                                  lambda m: events.append(latent.goal_reached_from_msg(m)),
                                  topics.qos_for(topics.GOAL_REACHED))
    # a radius wider than the board: the goal head sees its block at the goal from its first action on
    policy = graph.add(PolicyNode, ns.tiny_runner(action_head_input="goal", goal_memory=False, goal_reached_radius=10.0),
                       overrides=sim_time())
    planner_node = graph.add(PlannerNode, planner, overrides=sim_time(replan_every=200, replan_on_goal=replan_on_goal))
    graph.add(SimBridgeNode, overrides=sim_time(num_blocks=4, real_time_factor=2.0, max_steps=200))
    assert graph.spin_until(lambda: rec.step() >= 40, timeout=60)
    graph.spin_for(0.3)
    # the policy stays "at the goal" under every latent: one arrival, one event, naming the first latent
    assert len(events) == 1 and events[0][1] == 0 and policy.counts["goal_reached"] == 1
    if replan_on_goal:   # ... which the planner answers from a later frame, once
        assert [lat.seq for lat in rec.latents] == [0, 1] and planner_node.counts["goal_replans"] == 1
        assert rec.latents[1].stamp_ns > events[0][0]
    else:
        assert [lat.seq for lat in rec.latents] == [0] and planner_node.counts["goal_replans"] == 0
