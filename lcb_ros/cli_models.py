"""`lcb train ...`: the policy (here) and the planner commands (lcb_ros/training/train_lcb.py).

    lcb train policy --data /work/data/lt5 --out runs/policy --steps 20000 --eval-episodes 20
    lcb train policy --collect-episodes 300 --dagger-rounds 2 --out runs/policy   # no dataset needed
    lcb train controller --policy runs/policy --data /work/data/lt5 --out runs/policy_refit
    lcb train eval-policy --checkpoint lcb_ros/checkpoints/default/policy --episodes 50

Import-light: torch, pybullet and transformers are imported inside the handlers.
"""
from __future__ import annotations

import argparse
import importlib
import json


def _overrides(pairs: list[str]) -> dict:
    """KEY=VALUE PolicyConfig overrides; VALUE is JSON, a comma list of ints (conv_channels) or a bare word (a string)."""
    out = {}
    for pair in pairs or []:
        if "=" not in pair:
            raise ValueError(f"--set expects KEY=VALUE, got {pair!r}")
        key, value = pair.split("=", 1)
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            if "," in value:
                out[key] = [int(v) for v in value.split(",")]
            elif value.isidentifier():
                out[key] = value  # a bare word is a string: action_head_input=goal
            else:
                raise ValueError(f"--set {key}: {value!r} is not JSON") from None
        if isinstance(out[key], int) and key == "conv_channels":
            out[key] = [out[key]]
    return out


def _families(text: str | None) -> tuple:
    return tuple(f for f in (text or "").split(",") if f)


def cmd_train_policy(args) -> int:
    from lcb_ros.training.train_policy import TrainPolicyConfig, train_policy

    cfg = TrainPolicyConfig(
        data=tuple(args.data), out=args.out, collect_episodes=args.collect_episodes,
        collect_noise_std=args.collect_noise_std, collect_seed=args.collect_seed,
        dagger_rounds=args.dagger_rounds, dagger_episodes=args.dagger_episodes,
        dagger_max_steps=args.dagger_max_steps, expert_routes=args.expert_routes, steps=args.steps, batch_size=args.batch_size, lr=args.lr,
        weight_decay=args.weight_decay, warmup_steps=args.warmup_steps, seed=args.seed, threads=args.threads,
        log_every=args.log_every, save_every=args.save_every, eval_every=args.eval_every,
        eval_episodes=args.eval_episodes, eval_families=_families(args.eval_families),
        eval_seed=args.eval_seed, max_minutes=args.max_minutes, resume=args.resume,
        policy=_overrides(args.set))
    train_policy(cfg)
    return 0


def cmd_train_controller(args) -> int:
    from lcb_ros.training.train_controller import TrainControllerConfig, train_controller

    train_controller(TrainControllerConfig(
        policy=args.policy, data=tuple(args.data), out=args.out, steps=args.steps, batch_size=args.batch_size,
        lr=args.lr, weight_decay=args.weight_decay, warmup_steps=args.warmup_steps, reinit=args.reinit,
        seed=args.seed, threads=args.threads, log_every=args.log_every, eval_episodes=args.eval_episodes,
        eval_seed=args.eval_seed, goal_noise_m=args.goal_noise))
    return 0


def cmd_configure_policy(args) -> int:
    from lcb_ros.policy.configure import configure_policy

    out = configure_policy(args.policy, args.out, _overrides(args.set))
    print(f"wrote {out} ({', '.join(args.set)})")
    return 0


def cmd_adapt_policy(args) -> int:
    from lcb_ros.training.adapt_policy import AdaptPolicyConfig, adapt_policy

    adapt_policy(AdaptPolicyConfig(
        policy=args.policy, planner=args.planner, data=tuple(args.data), out=args.out, steps=args.steps,
        batch_size=args.batch_size, planner_share=args.planner_share, train_parts=args.train_parts, replan_every=args.replan_every, lr=args.lr,
        weight_decay=args.weight_decay, warmup_steps=args.warmup_steps, seed=args.seed, threads=args.threads,
        log_every=args.log_every, eval_episodes=args.eval_episodes, eval_seed=args.eval_seed))
    return 0


def cmd_eval_policy(args) -> int:
    import torch

    from lcb_ros.policy import DEFAULT_CHECKPOINT, PolicyRunner
    from lcb_ros.text_encoder import TextEncoder
    from lcb_ros.training.policy_eval import PolicyEvalConfig, evaluate_policy

    torch.set_num_threads(args.threads)
    runner = PolicyRunner.from_pretrained(args.checkpoint or DEFAULT_CHECKPOINT, num_threads=0)
    res = evaluate_policy(runner, TextEncoder.load(), PolicyEvalConfig(
        families=_families(args.families), episodes=args.episodes, seed=args.seed,
        num_blocks=args.num_blocks, max_steps=args.max_steps, verbose=args.verbose))
    print(f"mean success {res['mean_success']:.3f} over {len(res['per_family'])} families x "
          f"{res['episodes_per_family']} episodes ({res['seconds']} s)")
    for fam, rate in res["per_family"].items():
        print(f"  {fam:28s} {rate:.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    return 0


def register(top, groups) -> None:
    train = groups["train"]
    p = train.add_parser("policy", help="behaviour-clone the language-conditioned policy on demonstrations",
                         formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--data", nargs="*", default=[], help="dataset directories (lcb data generate --out)")
    p.add_argument("--collect-episodes", type=int, default=0,
                   help="also collect this many expert episodes per family in-process (DART noise on half)")
    p.add_argument("--collect-noise-std", type=float, default=0.01, help="DART noise std (m)")
    p.add_argument("--collect-seed", type=int, default=500_000)
    p.add_argument("--dagger-rounds", type=int, default=0, help="DAgger rounds spread over training")
    p.add_argument("--dagger-episodes", type=int, default=20, help="per family per DAgger round")
    p.add_argument("--dagger-max-steps", type=int, default=60, help="step cap of DAgger episodes")
    p.add_argument("--expert-routes", choices=("all", "named"), default="named",
                   help="expert of collected and DAgger episodes (must match the datasets')")
    p.add_argument("--out", required=True, help="output checkpoint directory")
    p.add_argument("--steps", type=int, default=20_000)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--weight-decay", type=float, default=1e-4)
    p.add_argument("--warmup-steps", type=int, default=500)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2, help="torch threads")
    p.add_argument("--log-every", type=int, default=200)
    p.add_argument("--save-every", type=int, default=2000)
    p.add_argument("--eval-every", type=int, default=0, help="steps between evaluations (0 = at the end)")
    p.add_argument("--eval-episodes", type=int, default=0, help="episodes per family (0 = no evaluation)")
    p.add_argument("--eval-families", default="", help="comma list (default: the five LT families)")
    p.add_argument("--eval-seed", type=int, default=1_000_000)
    p.add_argument("--max-minutes", type=float, default=0.0, help="wall-time budget: stop after it, the schedule annealing over it (0 = none)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/train_state")
    p.add_argument("--set", nargs="*", metavar="KEY=VALUE", help="PolicyConfig overrides, e.g. hidden_dim=128")
    p.set_defaults(func=cmd_train_policy)

    c = train.add_parser("controller", help="refit a goal-conditioned policy's action head on state alone "
                         "(lcb_ros/training/train_controller.py)", formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    c.add_argument("--policy", required=True, help="trained policy directory (action_head_input=goal)")
    c.add_argument("--data", nargs="+", required=True, help="dataset directories with expert goal points")
    c.add_argument("--out", required=True, help="output policy directory (the input policy, head refit)")
    c.add_argument("--steps", type=int, default=5_000)
    c.add_argument("--batch-size", type=int, default=512)
    c.add_argument("--lr", type=float, default=1e-3)
    c.add_argument("--weight-decay", type=float, default=1e-4)
    c.add_argument("--warmup-steps", type=int, default=200)
    c.add_argument("--reinit", action="store_true", help="start from fresh head weights")
    c.add_argument("--goal-noise", type=float, default=None, metavar="METRES",
                   help="Gaussian noise on the expert's points the head is fed (default: the policy's goal_input_noise_m)")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--threads", type=int, default=2, help="torch threads")
    c.add_argument("--log-every", type=int, default=500)
    c.add_argument("--eval-episodes", type=int, default=0, help="episodes per family after the fit (0 = none)")
    c.add_argument("--eval-seed", type=int, default=1_000_000)
    c.set_defaults(func=cmd_train_controller)

    g = train.add_parser("configure-policy", help="copy a trained policy with PolicyConfig fields changed and "
                         "its weights untouched, e.g. goal_box (lcb_ros/policy/configure.py)",
                         formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    g.add_argument("--policy", required=True, help="trained policy directory")
    g.add_argument("--out", required=True, help="output policy directory")
    g.add_argument("--set", nargs="+", required=True, metavar="KEY=VALUE",
                   help="PolicyConfig fields (JSON values), e.g. 'goal_box=[[0.2,0.55],[-0.2548,0.2548]]'")
    g.set_defaults(func=cmd_configure_policy)

    a = train.add_parser("adapt-policy", help="teach a policy to read a frozen planner's z_ACT: the policy's half "
                         "of LCB's joint phase (lcb_ros/training/adapt_policy.py)",
                         formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    a.add_argument("--policy", required=True, help="trained policy directory")
    a.add_argument("--planner", default="", help="LCB planner directory ('' = the shipped default)")
    a.add_argument("--data", nargs="+", required=True, help="dataset directories (lcb data generate --out)")
    a.add_argument("--out", required=True, help="output policy directory")
    a.add_argument("--steps", type=int, default=2_000)
    a.add_argument("--batch-size", type=int, default=64)
    a.add_argument("--planner-share", type=float, default=0.5, help="fraction of each batch on z_ACT")
    a.add_argument("--train-parts", choices=("readers", "all"), default="readers",
                   help="readers = only the layers z enters through (FiLM, slot choice, latent_proj); all = all but the action head")
    a.add_argument("--replan-every", type=int, default=40, help="demonstration steps between plans")
    a.add_argument("--lr", type=float, default=2e-4)
    a.add_argument("--weight-decay", type=float, default=1e-4)
    a.add_argument("--warmup-steps", type=int, default=100)
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--threads", type=int, default=2, help="torch threads")
    a.add_argument("--log-every", type=int, default=100)
    a.add_argument("--eval-episodes", type=int, default=0, help="oracle-language episodes per family after (0 = none)")
    a.add_argument("--eval-seed", type=int, default=1_000_000)
    a.set_defaults(func=cmd_adapt_policy)

    e = train.add_parser("eval-policy", help="oracle-language success of a policy checkpoint in the simulator",
                         formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    e.add_argument("--checkpoint", default=None, help="policy directory (default: the shipped one)")
    e.add_argument("--episodes", type=int, default=50, help="per family")
    e.add_argument("--families", default="", help="comma list (default: the five LT families)")
    e.add_argument("--seed", type=int, default=1_000_000)
    e.add_argument("--num-blocks", type=int, default=8)
    e.add_argument("--max-steps", type=int, default=200)
    e.add_argument("--threads", type=int, default=1)
    e.add_argument("--verbose", action="store_true")
    e.add_argument("--json", default=None, help="write the full result here")
    e.set_defaults(func=cmd_eval_policy)

    importlib.import_module("lcb_ros.training.curves").register_commands(train)     # `lcb train curves`
    # The planner engineer's commands (`lcb train lcb`, `lcb train language-planner`).
    try:
        planner_cli = importlib.import_module("lcb_ros.training.train_lcb")
    except ModuleNotFoundError as exc:
        if exc.name != "lcb_ros.training.train_lcb":
            raise
        return
    planner_cli.register_commands(train)
    importlib.import_module("lcb_ros.training.refit_act_head").register_commands(train)
    importlib.import_module("lcb_ros.training.recipe").register_commands(train)   # `lcb train recipe`
    # The 7-DoF arm's policy: `lcb train panda-policy`.
    importlib.import_module("lcb_ros.training.train_panda_policy").register_commands(train)
