"""robot:=panda over ROS, in one process: the sim bridge publishes both cameras, joint_states, ee
pose and gripper state that rebuild the env's proprioception; the policy answers every observation
with a 7-D arm_action (held before a latent, gripper kept); a chain advances subtask by subtask."""
import numpy as np
import pytest
import torch

import nodes_support as ns
from lcb_msgs_py import codecs, latent, panda, status, topics
from lcb_ros.nodes import panda_observation
from lcb_ros.nodes.common import DropCounter
from lcb_ros.nodes.policy_node import PolicyNode
from lcb_ros.policy.configuration_panda_policy import PandaPolicyConfig
from lcb_ros.policy.modeling_panda_policy import PandaPolicyModel
from lcb_ros.policy.panda_runner import PandaPolicyRunner
from lcb_ros.policy.runner import PolicyRunnerConfig
from sim_bridge.node import SimBridgeNode
from sim_bridge.node_panda import CONTROL_PERIOD_NS
from sim_bridge.panda.experts import make_expert


@pytest.fixture
def graph():
    g = ns.Graph()
    yield g
    g.close()


class Probe:
    def __init__(self, graph):
        self.node = graph.probe("panda_probe")
        self.assembler = panda_observation.make_assembler()
        self.drops = DropCounter(self.node.get_logger())
        self.observations = []
        panda_observation.subscribe(self.node, self.assembler, self.drops, on_complete=self.on_obs)
        self.actions, self.statuses, self.instructions = [], [], []
        sub = lambda t, cb: self.node.create_subscription(t.msg_class(), t.name, cb, topics.qos_for(t))  # noqa
        sub(topics.ARM_ACTION, self.on_action)
        sub(topics.TASK_STATUS, lambda m: self.statuses.append(status.status_from_msg(m)))
        sub(topics.INSTRUCTION, lambda m: self.instructions.append(m.data))
        self.pub_action = self.node.create_publisher(topics.ARM_ACTION.msg_class(), topics.ARM_ACTION.name,
                                                     topics.qos_for(topics.ARM_ACTION))
        self.pub_latent = self.node.create_publisher(topics.LATENT.msg_class(), topics.LATENT.name,
                                                     topics.qos_for(topics.LATENT))

    def on_action(self, msg):
        try:
            self.actions.append(panda.arm_action_from_msg(msg))
        except codecs.MalformedMessage:
            pass  # the malformed-message test publishes some on purpose

    def on_obs(self):
        stamp, parts = self.assembler.latest
        self.observations.append((stamp, panda_observation.observation(parts)))


def sim_params(**extra):
    return ns.params(use_sim_time=True, robot="panda", lockstep=True, **extra)


def tiny_panda_runner():
    torch.manual_seed(0)
    model = PandaPolicyModel(PandaPolicyConfig.tiny())
    return PandaPolicyRunner(model, PolicyRunnerConfig(num_threads=0))


def test_observation_topics_rebuild_the_envs_observation_exactly(graph):
    probe = Probe(graph)
    sim = graph.add(SimBridgeNode, overrides=sim_params(family="open_drawer", seed=2))
    assert graph.spin_until(lambda: probe.observations and probe.statuses, timeout=20)
    stamp, obs = probe.observations[-1]
    env_obs = sim.env._observation()
    np.testing.assert_allclose(obs["proprio"], env_obs.proprio, atol=1e-5)
    # the commanded target too (ee_target); euler compared modulo 2π (roll sits at ±π)
    np.testing.assert_allclose(obs["target"][:3], env_obs.target[:3], atol=1e-6)
    turn = np.angle(np.exp(1j * (obs["target"][3:] - env_obs.target[3:])))
    np.testing.assert_allclose(turn, 0.0, atol=1e-5)
    assert np.array_equal(obs["rgb_static"], env_obs.rgb_static) and obs["rgb_static"].shape == (200, 200, 3)
    assert np.array_equal(obs["rgb_gripper"], env_obs.rgb_gripper) and obs["rgb_gripper"].shape == (84, 84, 3)
    assert stamp == sim.obs_stamp_ns and probe.statuses[-1][0].family == "open_drawer"
    # lockstep: the action stamped with this observation steps the sim by one 30 Hz period
    probe.pub_action.publish(panda.arm_action_to_msg(np.array([1, 0, 0, 0, 0, 0, -1], np.float32), stamp))
    assert graph.spin_until(lambda: probe.observations[-1][0] == stamp + CONTROL_PERIOD_NS, timeout=10)
    assert probe.observations[-1][1]["proprio"][14] == -1.0  # the last gripper command is reported
    assert sim.counts["steps"] == 1 and sim.counts["late_actions"] == 0


def test_policy_holds_then_acts_with_7dof_actions_on_every_observation(graph):
    probe = Probe(graph)
    policy = graph.add(PolicyNode, tiny_panda_runner(), overrides=ns.params(use_sim_time=True, robot="panda",
                                                                            rate_hz=30.0))
    sim = graph.add(SimBridgeNode, overrides=sim_params(family="lift_red_block", seed=1))
    assert graph.spin_until(lambda: len(probe.actions) >= 5, timeout=30)
    held = list(probe.actions)
    assert all(np.array_equal(a, [0, 0, 0, 0, 0, 0, 1.0]) for _, a in held)  # open gripper kept
    assert policy.holds["no_latent"] >= 5
    instruction = probe.statuses[-1][0].instruction
    z = np.linspace(-1, 1, 16).astype(np.float32)
    probe.pub_latent.publish(latent.latent_to_msg(z, sim.obs_stamp_ns, latent.instruction_id(instruction), 0, 0))
    n = len(probe.actions)
    assert graph.spin_until(lambda: len(probe.actions) >= n + 10, timeout=30)
    acted = [a for _, a in probe.actions[n + 1:]]
    assert all(a.shape == (7,) and np.all(np.abs(a[:6]) <= 1) and a[6] in (-1.0, 1.0) for a in acted)
    assert any(np.any(a[:6] != 0) for a in acted) and policy.last_reason == "ok"
    stamps = [s for s, _ in probe.actions]
    assert len(stamps) == len(set(stamps)) and sim.counts["late_actions"] == 0


def test_a_chain_advances_subtask_by_subtask_with_new_instructions(graph):
    probe = Probe(graph)
    sim = graph.add(SimBridgeNode, overrides=sim_params(family="chain", seed=3))
    assert graph.spin_until(lambda: probe.observations, timeout=20)
    chain = list(sim.panda.chain)
    expert, task, acted = None, None, set()
    while len(sim.panda.results) < 2 and sim.counts["steps"] < 800:
        stamp = probe.observations[-1][0] if probe.observations else None
        if stamp is None or stamp in acted:
            graph.spin_for(0.005)
            continue
        if sim.env.task.name != task:
            task = sim.env.task.name
            expert = make_expert(task)
            expert.reset(sim.env)
        probe.pub_action.publish(panda.arm_action_to_msg(expert.act(sim.env).astype(np.float32), stamp))
        acted.add(stamp)
    graph.spin_for(0.3)
    assert [t for t, _ in sim.panda.results] == chain[:2] and all(ok for _, ok in sim.panda.results)
    families = [st.family for st, _ in probe.statuses]
    assert families[0] == chain[0] and chain[2] in families and not probe.statuses[-1][0].done
    assert len(set(probe.instructions)) >= 3 and probe.instructions[-1] == sim.env.task_info.instruction
    assert sim.panda.chain_values()["chain_completed"] == 2


def test_codecs_round_trip_and_reject_malformed():
    msg = panda.arm_action_to_msg(np.arange(7, dtype=np.float32) / 7, 123)
    stamp, a = panda.arm_action_from_msg(msg)
    assert stamp == 123 and np.allclose(a, np.arange(7) / 7)
    msg.layout.dim[1].label = "stamp=1"
    with pytest.raises(codecs.MalformedMessage, match="stamp_ns"):
        panda.arm_action_from_msg(msg)
    with pytest.raises(ValueError, match="7 values"):
        panda.arm_action_to_msg(np.zeros(6), 0)
    pose = panda.pose6_to_msg([0.4, 0.1, 0.2], [3.1, -0.2, 0.7], 5)
    np.testing.assert_allclose(panda.pose6_from_msg(pose), [0.4, 0.1, 0.2, 3.1, -0.2, 0.7], atol=1e-6)
    pose.pose.orientation.w = 2.0
    with pytest.raises(codecs.MalformedMessage, match="pose_quaternion"):
        panda.pose6_from_msg(pose)
    js = panda.joint_states_to_msg(np.arange(7), [0.01, 0.01], 0)
    js.name = js.name[::-1]
    js.position = js.position[::-1]
    np.testing.assert_array_equal(panda.arm_joints_from_msg(js), np.arange(7))
    with pytest.raises(codecs.MalformedMessage, match="width"):
        panda.gripper_state_from_msg(js)


def test_bad_panda_parameters_name_the_value(graph):
    with pytest.raises(ValueError, match="'juggle'"):
        graph.add(SimBridgeNode, overrides=ns.params(robot="panda", family="juggle"))
    with pytest.raises(ValueError, match="'humanoid'"):
        graph.add(SimBridgeNode, overrides=ns.params(robot="humanoid"))
    with pytest.raises(ValueError, match="400"):
        graph.add(SimBridgeNode, overrides=ns.params(robot="panda", subtask_steps=400))


def test_malformed_panda_messages_are_dropped_counted_and_survived(graph):
    probe = Probe(graph)
    policy = graph.add(PolicyNode, tiny_panda_runner(), overrides=ns.params(use_sim_time=True, robot="panda",
                                                                            rate_hz=30.0))
    sim = graph.add(SimBridgeNode, overrides=sim_params(family="turn_on_led", seed=0))
    assert graph.spin_until(lambda: probe.observations, timeout=20)
    stamp = probe.observations[-1][0]
    pub = lambda t: probe.node.create_publisher(t.msg_class(), t.name, topics.qos_for(t))  # noqa: E731
    joints, pose, wrist = pub(topics.JOINT_STATES), pub(topics.EE_POSE), pub(topics.GRIPPER_IMAGE)
    gripper = pub(topics.GRIPPER_STATE)
    bad_action = panda.arm_action_to_msg(np.zeros(7), stamp)
    bad_action.layout.dim = bad_action.layout.dim[:1]
    nan_action = panda.arm_action_to_msg(np.zeros(7), stamp)
    nan_action.data[0] = float("nan")
    bad_pose = panda.pose6_to_msg([0.4, 0, 0.2], [3.1, 0, 0], stamp + 1)
    bad_pose.pose.orientation.w = 5.0
    bad_joints = panda.joint_states_to_msg(np.zeros(7), [0, 0], stamp + 1)
    bad_joints.name = bad_joints.name[1:]
    graph.spin_for(0.3)  # let the new publishers match
    probe.pub_action.publish(bad_action)
    probe.pub_action.publish(nan_action)
    pose.publish(bad_pose)
    joints.publish(bad_joints)
    gripper.publish(panda._joint_msg(("width",), [0.01], stamp + 1))
    wrist.publish(codecs.image_to_msg(np.zeros((10, 10, 3), np.uint8), stamp + 1))
    expected_sim = {"arm_action:arm_action_layout", "arm_action:arm_action_not_finite"}
    expected_policy = {"ee_pose:pose_quaternion", "joint_states:joint_states", "gripper/state:gripper_state",
                       "gripper_camera/image_raw:image_size"}
    assert graph.spin_until(lambda: expected_sim <= set(sim.drops.counts)
                            and expected_policy <= set(policy.drops.counts), timeout=10), \
        (sim.drops.counts, policy.drops.counts)
    # both nodes live on: the policy keeps answering observations and the sim keeps stepping
    steps = sim.counts["steps"]
    assert graph.spin_until(lambda: sim.counts["steps"] >= steps + 3, timeout=10)
