"""`lcb run | launch | demo`, `lcb topic list | echo | hz | pub | info`,
`lcb bag record | info | echo | render | play`, `lcb data from-bags`.

The ROS 2 runtime for people without ros2cli / ros2 launch / rosbag2 (none install from PyPI).
Registration imports nothing heavy; each handler imports rclpy (and torch) lazily.
"""
from __future__ import annotations

import argparse
import sys

NODE_MODULES = {
    "planner_node": "lcb_ros.nodes.planner_node",
    "policy_node": "lcb_ros.nodes.policy_node",
    "sim_bridge_node": "sim_bridge.node",
    "recorder_node": "lcb_ros.nodes.recorder_node",
}


def register(top, groups) -> None:
    p = top.add_parser("run", help="run one node in this process (like `ros2 run lcb_ros NODE`)")
    p.add_argument("node", choices=sorted(NODE_MODULES))
    p.add_argument("ros_args", nargs=argparse.REMAINDER, help="--ros-args -p name:=value -r from:=to ...; "
                   "`lcb run NODE --help` lists the node's parameters and topics")
    p.set_defaults(func=cmd_run)

    p = top.add_parser("launch", help="start sim bridge, policy and planner (and a recorder) as separate "
                                      "processes; Ctrl-C stops them all")
    p.add_argument("--record", metavar="DIR", help="also run recorder_node writing one bag per episode to DIR")
    p.add_argument("--sim-time", action=argparse.BooleanOptionalAction, default=True,
                   help="use_sim_time for every node (the sim bridge publishes /clock); default on")
    p.add_argument("--config-dir", metavar="DIR", help="directory holding lcb.yaml (and lcb_sync.yaml) "
                                                       "(default: share/lcb_ros/config or the checkout's config/)")
    p.add_argument("--sync", action="store_true", help="synchronous comparison mode (loads lcb_sync.yaml)")
    p.add_argument("--log-dir", metavar="DIR", help="write each node's output to DIR/<node>.log "
                                                    "instead of the terminal")
    p.add_argument("-p", "--param", action="append", default=[], metavar="NODE:NAME:=VALUE",
                   help="extra parameter for one node, e.g. policy_node:latent_timeout:=2.0")
    p.set_defaults(func=cmd_launch)

    p = top.add_parser("demo", help="the whole system on the shipped checkpoint: one episode per "
                                    "Language-Table family through ROS in sim time, bags, GIF, summary")
    p.add_argument("--checkpoint", metavar="DIR", help="checkpoint dir (default: lcb_ros/checkpoints/default)")
    p.add_argument("--out", metavar="DIR", default="runs/demo", help="where bags, logs and the GIF go")
    p.add_argument("--json", metavar="PATH", help="also write episodes and rates as JSON")
    p.add_argument("--families", nargs="+", metavar="FAMILY", help="default: the five LT families")
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode (others: +1 each)")
    p.add_argument("--max-steps", type=int, default=None, help="step limit per episode (default: the bridge's)")
    p.add_argument("--real-time-factor", type=float, default=2.0,
                   help="sim time per wall time; > 1 runs faster than real time (the planner's latency "
                        "grows with it in sim time); default 2")
    p.add_argument("--timeout", type=float, default=900.0, help="wall-clock limit for the whole demo, s")
    p.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID (default: derived from the pid)")
    p.add_argument("--robot", choices=("pushing", "panda"), default="pushing",
                   help="panda: 5-task chains on the 7-DoF arm (docs/panda.md) instead of the pushing table")
    p.add_argument("--chains", type=int, default=1, help="panda: chains to run (seeds --seed, --seed+1, ...)")
    p.add_argument("--method", choices=("oracle-language", "lcb"), default="oracle-language",
                   help="panda: what conditions the policy")
    p.set_defaults(func=cmd_demo)

    t = groups["topic"]
    p = t.add_parser("list", help="topic names and types on the ROS graph")
    p.add_argument("--wait", type=float, default=3.0, help="seconds to let discovery run")
    p.set_defaults(func=cmd_topic_list)
    p = t.add_parser("echo", help="print messages of a topic as YAML")
    p.add_argument("topic")
    p.add_argument("--count", "-n", type=int, default=0, help="stop after N messages (0 = never)")
    p.add_argument("--timeout", type=float, default=0.0, help="stop after S seconds (0 = never)")
    p.add_argument("--full", action="store_true", help="print long arrays in full")
    p.set_defaults(func=cmd_topic_echo)
    p = t.add_parser("hz", help="print the receive rate of a topic")
    p.add_argument("topic")
    p.add_argument("--window", type=int, default=100, help="rate over the last N messages")
    p.add_argument("--duration", type=float, default=0.0, help="stop after S seconds (0 = never)")
    p.add_argument("--use-sim-time", action="store_true", help="measure in ROS (sim) time from /clock")
    p.set_defaults(func=cmd_topic_hz)
    p = t.add_parser("info", help="publishers and subscriptions of a topic with their QoS, and the pairs "
                                  "whose QoS cannot connect")
    p.add_argument("topic")
    p.add_argument("--wait", type=float, default=3.0, help="seconds to let discovery run")
    p.set_defaults(func=cmd_topic_info)
    p = t.add_parser("pub", help="publish a message given as YAML, e.g. task/start \"{data: separate 3}\"")
    p.add_argument("topic")
    p.add_argument("values", nargs="?", default="{}", help="the message's fields as YAML (default: all defaults)")
    p.add_argument("--type", help="pkg/msg/Type, for a topic outside the runtime's contract")
    p.add_argument("--times", type=int, default=1, help="publish N times (default 1)")
    p.add_argument("--rate", type=float, default=1.0, help="repeats per second with --times (default 1)")
    p.add_argument("--wait", type=float, default=5.0, help="seconds to wait for a subscriber (default 5)")
    p.set_defaults(func=cmd_topic_pub)

    b = groups["bag"]
    p = b.add_parser("record", help="run recorder_node: one MCAP bag per episode of every runtime topic")
    p.add_argument("out_dir")
    p.add_argument("--topics", nargs="+", help="subset of the contract's topics (default: all recorded)")
    p.add_argument("--sim-time", action=argparse.BooleanOptionalAction, default=True,
                   help="stamp bag messages with sim time from /clock; default on")
    p.set_defaults(func=cmd_bag_record)
    p = b.add_parser("info", help="episode metadata and topic counts of bags")
    p.add_argument("path", help="a bag directory, or a directory of bags")
    p.set_defaults(func=cmd_bag_info)
    p = b.add_parser("echo", help="a recorded topic's messages as YAML with their log times (like lcb topic echo)")
    p.add_argument("path", help="a bag directory")
    p.add_argument("topic", help="a topic as `lcb bag info` lists it, e.g. planner/reply")
    p.add_argument("--count", "-n", type=int, default=0, help="stop after N messages (0 = all)")
    p.add_argument("--full", action="store_true", help="print long arrays in full")
    p.set_defaults(func=cmd_bag_echo)
    p = b.add_parser("render", help="a bag's episode as a GIF or PNG strip, each frame with the request, "
                                    "the planner's reply and the step (HOLD / SUCCESS marked)")
    p.add_argument("path", help="a bag directory")
    p.add_argument("--out", required=True, help="ep.gif (every frame, real time) or ep.png (a strip of 8)")
    p.add_argument("--every", type=int, default=1, help="keep every N-th frame (default 1)")
    p.set_defaults(func=cmd_bag_render)
    p = b.add_parser("play", help="publish bags back onto the ROS graph, paced as recorded (with their /clock)")
    p.add_argument("path", help="a bag directory, or a directory of bags (played in episode order)")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed; 2 = twice as fast (default 1)")
    p.add_argument("--topics", nargs="+", help="play only these topics (names as `lcb bag info` lists them)")
    p.add_argument("--exclude", nargs="+", help="play all topics but these, e.g. /clock beside a live sim")
    p.add_argument("--delay", type=float, default=1.0, metavar="S",
                   help="wall seconds to wait before the first message, for subscribers to be discovered")
    p.add_argument("--wait-for", metavar="TOPIC",
                   help="a recorded output of the node under test (e.g. action): not played; where the bag "
                        "logged one, wait for the live node's with the same stamp before going on")
    p.add_argument("--wait-timeout", type=float, default=0.5, metavar="S",
                   help="with --wait-for: wall seconds to wait for each answer (default 0.5)")
    p.set_defaults(func=cmd_bag_play)

    p = groups["data"].add_parser("from-bags", help="convert recorded episode bags into the training "
                                                    "dataset format (same as `lcb data generate`)")
    p.add_argument("bags", help="a bag directory, or a directory of bags")
    p.add_argument("--out", required=True, help="dataset root (DIR/<family>/ep_<seed>/)")
    p.add_argument("--image-size", default="160x90", help="WxH of stored frames")
    p.add_argument("--only-success", action="store_true", help="skip failed episodes")
    p.add_argument("--max-missing-frames", type=float, default=0.02, metavar="FRACTION",
                   help="fill up to this fraction of lost (best-effort) camera frames with the previous "
                        "frame; episodes losing more are skipped (default 0.02)")
    p.add_argument("--num-blocks", type=int, default=8, choices=(4, 8),
                   help="blocks on the board when recorded (bags do not hold it); default 8")
    p.set_defaults(func=cmd_from_bags)


def cmd_run(args) -> int:
    import importlib

    ros_args = list(args.ros_args)
    if ros_args and ros_args[0] == "--":
        ros_args = ros_args[1:]
    if ros_args[:1] in (["-h"], ["--help"]):  # rclpy would ignore it and start the node
        from lcb_ros.nodes.node_help import node_help

        print(node_help(args.node))
        return 0
    module = importlib.import_module(NODE_MODULES[args.node])
    # rclpy.init() reads sys.argv; nodes see the argv `ros2 run` would give them
    sys.argv = [args.node, *ros_args]
    return int(module.main() or 0)


def cmd_launch(args) -> int:
    from lcb_ros.runtime.launch import launch

    return launch(record_dir=args.record, sim_time=args.sim_time, config_dir=args.config_dir,
                  log_dir=args.log_dir, params=args.param, sync=args.sync)


def cmd_demo(args) -> int:
    from lcb_ros.runtime.demo import DemoConfig, run_demo

    if args.robot == "panda":
        from lcb_ros.runtime.panda_demo import main as panda_demo

        argv = ["--method", args.method, "--chains", str(args.chains), "--seed", str(args.seed),
                "--out-dir", args.out, "--timeout", str(args.timeout)]
        if args.checkpoint:
            argv += ["--checkpoint", args.checkpoint]
        if args.json:
            argv += ["--json", args.json]
        if args.real_time_factor != 2.0:  # the pushing default; the arm's demo runs at 1x unless asked
            argv += ["--real-time-factor", str(args.real_time_factor)]
        return panda_demo(argv)

    config = DemoConfig(checkpoint=args.checkpoint, out_dir=args.out, json_path=args.json,
                        families=args.families, seed=args.seed, max_steps=args.max_steps,
                        real_time_factor=args.real_time_factor, timeout_s=args.timeout,
                        domain_id=args.domain_id)
    return run_demo(config)


def cmd_topic_list(args) -> int:
    from lcb_ros.runtime import topic_tools

    return topic_tools.topic_list(wait_s=args.wait)


def cmd_topic_echo(args) -> int:
    from lcb_ros.runtime import topic_tools

    return topic_tools.topic_echo(args.topic, count=args.count, timeout_s=args.timeout, full=args.full)


def cmd_topic_hz(args) -> int:
    from lcb_ros.runtime import topic_tools

    return topic_tools.topic_hz(args.topic, window=args.window, duration_s=args.duration,
                                use_sim_time=args.use_sim_time)


def cmd_topic_info(args) -> int:
    from lcb_ros.runtime import topic_info

    return topic_info.topic_info(args.topic, wait_s=args.wait)


def cmd_topic_pub(args) -> int:
    from lcb_ros.runtime import topic_pub

    try:
        return topic_pub.topic_pub(args.topic, args.values, type_name=args.type, times=args.times,
                                   rate_hz=args.rate, wait_s=args.wait)
    except ValueError as exc:
        print(f"lcb topic pub: {exc}", file=sys.stderr)
        return 2


def cmd_bag_record(args) -> int:
    from lcb_ros.nodes import recorder_node

    ros_args = ["--ros-args", "-p", f"out_dir:={args.out_dir}", "-p", f"use_sim_time:={str(args.sim_time).lower()}"]
    if args.topics:
        ros_args += ["-p", "topics:=[" + ",".join(args.topics) + "]"]
    sys.argv = ["recorder_node", *ros_args]
    return recorder_node.main()


def cmd_bag_info(args) -> int:
    from lcb_ros import bags

    try:
        paths = bags.find_bags(args.path)
    except ValueError as exc:
        print(f"lcb bag info: {exc}", file=sys.stderr)
        return 2
    if not paths:
        print(f"lcb bag info: no bags (metadata.yaml) under {args.path!r}", file=sys.stderr)
        return 2
    for path in paths:
        info = bags.read_bag_info(path)
        print(f"bag: {info.path}")
        ep = info.episode
        if ep is not None:
            print(f"  episode {ep.episode_id}: family={ep.family} seed={ep.seed} steps={ep.steps} "
                  f"success={ep.success} done={ep.done}")
            print(f"  instruction: {ep.instruction}")
        print(f"  duration: {info.duration_s:.3f} s   messages: {info.message_count}")
        width = max((len(n) for n in info.topics), default=0)
        for name, t in sorted(info.topics.items()):
            carried = "  (+1 carried over)" if name in info.carried_over else ""
            print(f"  {name:<{width}}  {t['count']:>6}  {t['type']}{carried}")
    return 0


def cmd_bag_echo(args) -> int:
    from lcb_ros.runtime.bag_echo import bag_echo

    try:
        return bag_echo(args.path, args.topic, count=args.count, full=args.full)
    except ValueError as exc:
        print(f"lcb bag echo: {exc}", file=sys.stderr)
        return 2


def cmd_bag_render(args) -> int:
    from lcb_ros.runtime.bag_render import render_bag

    try:
        out = render_bag(args.path, args.out, every=args.every)
    except ValueError as exc:
        print(f"lcb bag render: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


def cmd_bag_play(args) -> int:
    from lcb_ros.runtime import bag_player

    try:
        return bag_player.play(args.path, rate=args.rate, topics=args.topics, exclude=args.exclude,
                               delay_s=args.delay, wait_for=args.wait_for,
                               wait_timeout_s=args.wait_timeout)
    except ValueError as exc:
        print(f"lcb bag play: {exc}", file=sys.stderr)
        return 2


def cmd_from_bags(args) -> int:
    from lcb_ros.runtime.bag_dataset import bags_to_dataset, parse_image_size

    try:
        size = parse_image_size(args.image_size)
        written = bags_to_dataset(args.bags, args.out, image_size=size, only_success=args.only_success,
                                  num_blocks=args.num_blocks, max_missing_frames=args.max_missing_frames)
    except ValueError as exc:
        print(f"lcb data from-bags: {exc}", file=sys.stderr)
        return 2
    for line in written:
        print(line)
    print(f"{sum(line.startswith('wrote') for line in written)} episodes written to {args.out}")
    return 0
