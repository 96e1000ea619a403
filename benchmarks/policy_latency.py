"""Policy inference latency per control step, batch 1, CPU.

    python benchmarks/policy_latency.py [--checkpoint DIR] [--baseline DIR] [--iters 2000] [--threads 1]
                                        [--processes N] [--json PATH]

Measures, in the same run:
- `runner_ms`: PolicyRunner.act on a 320x180 camera frame (resize + tensors + forward + clip) as
  the policy node runs it (its default `trace: true`: a frozen TorchScript trace of the network):
  what the node pays per step. This is the headline (`p99_ms`).
- baseline `eager_runner_ms`: the same with `trace=False`, timed in the same loop (the runners
  alternate step by step, so load bursts hit both alike), and `traced_over_eager_p50`.
- baseline `recomputed_latent_runner_ms`: the traced runner as it was before the latent code was
  cached (the trace computes FiLM, the block-slot choice and latent_proj from z at every step),
  in the same loop, and `cached_over_recomputed_p50`.
- `model_ms`: PolicyModel.select_action on a ready batch (the eager network alone), and
  `model_no_inference_mode_ms`: the same forward under torch.no_grad (what inference mode buys).
- with `--baseline DIR`: `baseline_runner_ms`, that checkpoint's traced PolicyRunner.act in the
  same alternating loop, and `runner_over_baseline_p50`.
- with `--alternatives`: the forms of running the network that the trace was chosen over, in the
  same loop: `compiled_runner_ms` (torch.compile, inductor, compiled at its first step) and
  `bf16_runner_ms` (the trace under bfloat16 autocast), each with its p50 over the runner's and
  the largest action difference from the runner's.
- with `--processes N`: the traced runner alone in N fresh processes, one after the other
  (`p99_ms_by_process`, `p99_ms_median_over_processes`). On a shared VM one process's tail moves by
  half or more from the next one's with nothing changed, so one p99 is a sample, not the machine's.
Target (issue 3): p99 <= 2 ms. Saves JSON + a markdown table under benchmarks/results/.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def percentiles(samples_s: list[float]) -> dict:
    ms = np.asarray(samples_s) * 1e3
    return {"p50": float(np.percentile(ms, 50)), "p95": float(np.percentile(ms, 95)),
            "p99": float(np.percentile(ms, 99)), "mean": float(ms.mean())}


def cpu_jiffies() -> tuple[int, int] | None:
    """(steal, total) CPU jiffies since boot from /proc/stat, or None off Linux. On a VM, steal is
    the time the host gave this machine's CPUs to others: the share of it during a timed loop says
    how much of a slow run is the host's doing rather than the code's."""
    try:
        with open("/proc/stat") as f:
            fields = [int(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])


def machine_info() -> dict:
    import torch

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    except OSError:
        commit = ""
    from lcb_ros.host_info import cpu_model

    return {"commit": commit, "python": platform.python_version(), "torch": torch.__version__,
            "cpu": cpu_model(), "cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(),
            "load_avg_1min": os.getloadavg()[0]}


def timed(fn, iters: int, warmup: int) -> list[float]:
    """Seconds per call of fn over `iters` calls, after `warmup` untimed ones."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(iters):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def fixed_inputs(latent_dim: int) -> tuple[dict, np.ndarray]:
    """The observation and unit latent every timed step acts on (seeded, the same in every process)."""
    rng = np.random.default_rng(0)
    obs = {"rgb": rng.integers(0, 256, (180, 320, 3), dtype=np.uint8),
           "effector_xy": np.array([0.35, 0.0], np.float32), "effector_target_xy": np.array([0.35, 0.0], np.float32)}
    latent = rng.standard_normal(latent_dim).astype(np.float32)
    return obs, latent / np.linalg.norm(latent)


def runner_alone(model, iters: int, warmup: int, threads: int) -> dict:
    """Percentiles of the traced PolicyRunner.act alone in this process (each of --processes)."""
    from lcb_ros.policy import PolicyRunner, PolicyRunnerConfig

    runner = PolicyRunner(model, PolicyRunnerConfig(num_threads=threads, trace=True))
    obs, latent = fixed_inputs(model.config.latent_dim)
    return percentiles(timed(lambda: runner.act(obs, latent, 0.0), iters, warmup))


def in_fresh_processes(n: int, checkpoint: str | None, iters: int, warmup: int, threads: int) -> list[dict]:
    """runner_alone in n new interpreters, one after the other."""
    argv = [sys.executable, str(Path(__file__).resolve()), "--runner-alone", "--iters", str(iters),
            "--warmup", str(warmup), "--threads", str(threads)] + (["--checkpoint", checkpoint] if checkpoint else [])
    runs = []
    for _ in range(n):
        done = subprocess.run(argv, capture_output=True, text=True, check=True)
        runs.append(json.loads(done.stdout.strip().splitlines()[-1]))
    return runs


def main(argv=None) -> int:
    import torch

    from lcb_ros.policy import DEFAULT_CHECKPOINT, PolicyConfig, PolicyModel, PolicyRunner, PolicyRunnerConfig
    from lcb_ros.policy.runner import _PositionalPolicy, trace_policy

    class RecomputedLatentRunner(PolicyRunner):
        """The baseline: every step's trace takes z itself instead of the cached latent code."""

        def _latent_code(self, z, latent):
            self._step_latent = latent
            return {}

        def _network(self, batch, code, return_goal):
            batch = dict(batch, latent=self._step_latent)
            key = (tuple(sorted(batch)), return_goal)
            if key not in self._traced:
                self._traced[key] = trace_policy(self.model, batch, None, return_goal)
            with torch.inference_mode():
                return self._traced[key](*(batch[n] for n in key[0]))

    class Bf16Autocast(torch.nn.Module):
        def __init__(self, inner):
            super().__init__()
            self.inner = inner

        def forward(self, *tensors):
            with torch.autocast("cpu", dtype=torch.bfloat16):
                out = self.inner(*tensors)
            return tuple(o.float() for o in out) if isinstance(out, tuple) else out.float()

    def compiled(module, args):
        return torch.compile(module)   # compiled at its first call

    def bf16_trace(module, args):
        return torch.jit.freeze(torch.jit.trace(Bf16Autocast(module).eval(), args, check_trace=False))

    class AlternativeRunner(PolicyRunner):
        """An alternative to the frozen trace: `build(module, args)` makes the callable that runs
        the network (the runner's positional module) in its place."""

        def __init__(self, build, *a, **k):
            super().__init__(*a, **k)
            self.build = build

        def _network(self, batch, code, return_goal):
            key = (tuple(sorted(batch)), return_goal)
            args = tuple(batch[n] for n in key[0]) + tuple(code[n] for n in sorted(code))
            with torch.inference_mode():
                if key not in self._traced:
                    module = _PositionalPolicy(self.model, key[0], tuple(sorted(code)), return_goal).eval()
                    self._traced[key] = self.build(module, args)
                return self._traced[key](*args)

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", default=None, help="policy dir (default: shipped; falls back to an untrained default config)")
    ap.add_argument("--iters", type=int, default=2000)
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--baseline", default=None,
                    help="another policy dir, timed in the same loop (alternating steps) as a baseline")
    ap.add_argument("--alternatives", action="store_true",
                    help="also time torch.compile and a bfloat16-autocast trace of the network in the same loop")
    ap.add_argument("--processes", type=int, default=0,
                    help="also time the traced runner alone in this many fresh processes, one after the other")
    ap.add_argument("--runner-alone", action="store_true",
                    help="only time the traced runner in this process and print its percentiles as JSON "
                         "(what each of --processes runs); writes no file")
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "policy_latency.json"))
    args = ap.parse_args(argv)
    if args.processes < 0:
        raise SystemExit(f"--processes must be >= 0, got {args.processes}")

    ckpt = Path(args.checkpoint) if args.checkpoint else DEFAULT_CHECKPOINT
    if (ckpt / "model.safetensors").exists():
        model, source = PolicyModel.from_pretrained(ckpt), str(ckpt.relative_to(ROOT) if ckpt.is_relative_to(ROOT) else ckpt)
    elif args.checkpoint:
        raise SystemExit(f"no policy checkpoint in {args.checkpoint!r}")
    else:
        model, source = PolicyModel(PolicyConfig()).eval(), "untrained default PolicyConfig()"
    if args.runner_alone:
        print(json.dumps(runner_alone(model, args.iters, args.warmup, args.threads)))
        return 0
    runner = PolicyRunner(model, PolicyRunnerConfig(num_threads=args.threads, trace=True))
    eager = PolicyRunner(model, PolicyRunnerConfig(num_threads=args.threads))
    cfg = model.config
    obs, latent = fixed_inputs(cfg.latent_dim)

    runners = {"runner": runner, "eager": eager,
               "recomputed": RecomputedLatentRunner(model, PolicyRunnerConfig(num_threads=args.threads, trace=True))}
    if not np.allclose(runners["recomputed"].act(obs, latent, 0.0).action, runner.act(obs, latent, 0.0).action,
                       atol=1e-6):
        raise SystemExit("the recomputed-latent baseline does not act as the runner: not a like-for-like baseline")
    if args.baseline:
        runners["baseline"] = PolicyRunner.from_pretrained(args.baseline, num_threads=args.threads, trace=True)
    alternative_diff = {}
    if args.alternatives:
        for name, build in (("compiled", compiled), ("bf16", bf16_trace)):
            runners[name] = AlternativeRunner(build, model, PolicyRunnerConfig(num_threads=args.threads, trace=True))
            alternative_diff[name] = float(np.abs(runners[name].act(obs, latent, 0.0).action
                                                  - runner.act(obs, latent, 0.0).action).max())
    # Round robin over the runners, step by step, so load bursts hit them alike.
    stamps: dict = {name: [] for name in runners}
    jiffies_before = cpu_jiffies()
    for i in range(args.warmup + args.iters):
        for name, r in runners.items():
            t = time.perf_counter()
            r.act(obs, latent, 0.0)
            if i >= args.warmup:
                stamps[name].append(time.perf_counter() - t)
    jiffies_after = cpu_jiffies()
    steal_share = None
    if jiffies_before and jiffies_after and jiffies_after[1] > jiffies_before[1]:
        steal_share = (jiffies_after[0] - jiffies_before[0]) / (jiffies_after[1] - jiffies_before[1])
    runner_t, eager_t, base_t = stamps["runner"], stamps["eager"], stamps.get("baseline", [])
    batch = runner._prepare(obs)
    batch["latent"] = torch.from_numpy(latent)[None]
    model_t = timed(lambda: model.select_action(batch), args.iters, args.warmup)

    def no_grad_forward():
        with torch.no_grad():
            model.predict(batch)
    baseline_t = timed(no_grad_forward, args.iters, args.warmup)

    command = " ".join(["python benchmarks/policy_latency.py", *(sys.argv[1:] if argv is None else argv)])
    res = {"benchmark": "policy_latency", "command": command, "checkpoint": source, "parameters": model.num_parameters(),
           "image": f"{cfg.image_width}x{cfg.image_height}", "camera": "320x180", "iters": args.iters,
           "runner_ms": percentiles(runner_t), "model_ms": percentiles(model_t),
           "model_no_inference_mode_ms": percentiles(baseline_t), "eager_runner_ms": percentiles(eager_t),
           "recomputed_latent_runner_ms": percentiles(stamps["recomputed"]), "machine": machine_info()}
    res["machine"]["steal_share_timed_loop"] = steal_share
    res["traced_over_eager_p50"] = res["runner_ms"]["p50"] / res["eager_runner_ms"]["p50"]
    res["cached_over_recomputed_p50"] = res["runner_ms"]["p50"] / res["recomputed_latent_runner_ms"]["p50"]
    if base_t:
        res["baseline"] = args.baseline
        res["baseline_runner_ms"] = percentiles(base_t)
        res["runner_over_baseline_p50"] = res["runner_ms"]["p50"] / res["baseline_runner_ms"]["p50"]
    alternative_names = {"compiled": "alternative: torch.compile (inductor)",
                         "bf16": "alternative: traced under bfloat16 autocast"}
    for name in alternative_diff:
        res[f"{name}_runner_ms"] = percentiles(stamps[name])
        res[f"{name}_over_runner_p50"] = res[f"{name}_runner_ms"]["p50"] / res["runner_ms"]["p50"]
        res[f"{name}_max_action_diff"] = alternative_diff[name]
    res["p99_ms"] = res["runner_ms"]["p99"]
    res["target_p99_ms"] = 2.0
    res["meets_target"] = res["p99_ms"] <= 2.0
    by_process = in_fresh_processes(args.processes, args.checkpoint, args.iters, args.warmup, args.threads)
    if by_process:
        res["runner_alone_ms_by_process"] = by_process
        res["p99_ms_by_process"] = [r["p99"] for r in by_process]
        res["p99_ms_median_over_processes"] = float(np.median(res["p99_ms_by_process"]))
        res["processes_meeting_target"] = sum(p <= 2.0 for p in res["p99_ms_by_process"])
    rows = [("PolicyRunner.act (320x180 frame), traced as the node runs it", res["runner_ms"]),
            ("baseline: PolicyRunner.act, eager (trace=False)", res["eager_runner_ms"]),
            ("baseline: traced, latent code recomputed every step", res["recomputed_latent_runner_ms"]),
            ("model.select_action (eager network alone)", res["model_ms"]),
            ("baseline: no_grad predict", res["model_no_inference_mode_ms"])]
    if base_t:
        rows.insert(2, (f"baseline checkpoint {args.baseline}: PolicyRunner.act, traced", res["baseline_runner_ms"]))
    rows += [(f"{alternative_names[n]}, PolicyRunner.act", res[f"{n}_runner_ms"]) for n in alternative_diff]
    table = ["| path | p50 ms | p95 ms | p99 ms |", "|---|---|---|---|"]
    table += [f"| {name} | {r['p50']:.3f} | {r['p95']:.3f} | {r['p99']:.3f} |" for name, r in rows]
    steal = "" if steal_share is None else f", {100 * steal_share:.1f} % of CPU time stolen by the host in the timed loop"
    md = (f"# policy_latency\n\n`{command}` at commit "
          f"`{res['machine']['commit'][:10]}`; {source}, {res['parameters']:,} params, input {res['image']}, "
          f"batch 1, {args.iters} iters; {res['machine']['cpu']} ({res['machine']['cpu_count']} cores, "
          f"load {res['machine']['load_avg_1min']:.2f}{steal}).\n\n" + "\n".join(table) +
          f"\n\np99 (runner) = {res['p99_ms']:.3f} ms; target <= 2 ms: {'met' if res['meets_target'] else 'NOT met'}. "
          f"Traced runner p50 / eager runner p50 (alternating steps) = {res['traced_over_eager_p50']:.2f}; "
          f"/ recomputed-latent runner p50 = {res['cached_over_recomputed_p50']:.2f}."
          + (f" Runner p50 / baseline checkpoint's runner p50 (alternating steps) = "
             f"{res['runner_over_baseline_p50']:.2f}." if base_t else "")
          + "".join(f" {alternative_names[n]}: p50 {res[f'{n}_over_runner_p50']:.2f}x the runner's, actions within "
                    f"{res[f'{n}_max_action_diff']:.1e} of its." for n in alternative_diff) + "\n"
          + (f"\nThe traced runner alone in {len(by_process)} fresh processes, one after the other:\n\n"
             "| process | p50 ms | p95 ms | p99 ms |\n|---|---|---|---|\n"
             + "".join(f"| {i + 1} | {r['p50']:.3f} | {r['p95']:.3f} | {r['p99']:.3f} |\n" for i, r in enumerate(by_process))
             + f"\nMedian p99 over the processes {res['p99_ms_median_over_processes']:.3f} ms; "
               f"{res['processes_meeting_target']} of {len(by_process)} processes within 2 ms.\n" if by_process else ""))
    print(md)
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    out.with_suffix(".md").write_text(md)
    print(f"saved {out} and {out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
