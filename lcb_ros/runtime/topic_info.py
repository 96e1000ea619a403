"""`lcb topic info TOPIC`: who publishes and subscribes, with what QoS, and which pairs cannot talk.

The ROS 2 trap this is for: a publisher and a subscription whose QoS do not match never connect,
and neither side says so in its output (a volatile publisher and a transient-local subscription,
a best-effort publisher and a reliable subscription, an offered deadline longer than the
requested one). `ros2 topic info -v` lists the profiles; this also checks each pair with rclpy's
own rule (`qos_check_compatible`) and prints the reason.
"""
from __future__ import annotations


def qos_summary(profile) -> str:
    """e.g. 'reliable, transient_local, deadline 10 s' (+ 'keep_last N' when known)."""
    from rclpy.qos import HistoryPolicy

    parts = [profile.reliability.name.lower(), profile.durability.name.lower()]
    # discovery does not carry a remote endpoint's history (rclpy reports UNKNOWN): shown when known
    if profile.history == HistoryPolicy.KEEP_LAST:
        parts.append(f"keep_last {profile.depth}")
    elif profile.history == HistoryPolicy.KEEP_ALL:
        parts.append("keep_all")
    deadline_ns = profile.deadline.nanoseconds
    if 0 < deadline_ns < 2**62:  # "infinite" is a huge value, not zero, in some rmw reports
        parts.append(f"deadline {deadline_ns / 1e9:g} s")
    return ", ".join(parts)


def endpoint_name(info) -> str:
    namespace = info.node_namespace.rstrip("/")
    return f"{namespace}/{info.node_name}"


def incompatible_pairs(publishers: list, subscriptions: list) -> list[tuple[str, str, str]]:
    """(publisher node, subscription node, why) for every pair that DDS will not connect."""
    from rclpy.qos import QoSCompatibility, qos_check_compatible

    pairs = []
    for pub in publishers:
        for sub in subscriptions:
            verdict, reason = qos_check_compatible(pub.qos_profile, sub.qos_profile)
            if verdict == QoSCompatibility.ERROR:
                pairs.append((endpoint_name(pub), endpoint_name(sub), reason.strip().rstrip(";")))
    return pairs


def topic_info(topic: str, wait_s: float = 3.0) -> int:
    from lcb_ros.runtime.topic_tools import ToolGraph, run_tool

    def body():
        g = ToolGraph("lcb_topic_info")
        try:
            g.spin_for(wait_s)  # discovery
            name = g.node.resolve_topic_name(topic)
            types = dict(g.node.get_topic_names_and_types()).get(name)
            if not types:
                raise ValueError(f"no topic {name!r} on the graph after {wait_s:g} s "
                                 f"(is ROS_DOMAIN_ID the same as the nodes'?)")
            pubs = g.node.get_publishers_info_by_topic(name)
            subs = g.node.get_subscriptions_info_by_topic(name)
            print(f"Topic: {name}\nType: {', '.join(types)}")
            for title, endpoints in (("Publishers", pubs), ("Subscriptions", subs)):
                print(f"{title}: {len(endpoints)}")
                width = max((len(endpoint_name(e)) for e in endpoints), default=0)
                for e in sorted(endpoints, key=endpoint_name):
                    print(f"  {endpoint_name(e):<{width}}  {qos_summary(e.qos_profile)}")
            bad = incompatible_pairs(pubs, subs)
            print("Incompatible QoS: " + ("none" if not bad else f"{len(bad)} pair(s)"))
            for pub, sub, why in bad:
                print(f"  {pub} -> {sub}: {why}")
        finally:
            g.close()
        return 0
    return run_tool(body)
