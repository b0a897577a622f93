"""Certified plans against the paper's uniform-Boole plans: every benchmark at every paper
Delta, in each contact form.

For each (system, Delta, contact): `sdlcs_jax.certify` (which plans the uniform plan first,
calibrates on calibration seeds and certifies on the certificate seed); the uniform plan is
verified on as many fresh samples with another independent seed. Recorded: both costs, both
obtained P with 95 % Clopper-Pearson intervals, P / Delta, the loop's planner runs and stop
reason, its wall and CPU seconds, and how much of it the planner took. The targets of issue
14 (upper bound <= Delta; P >= 0.5 Delta; cost <= uniform; <= 60 s per certified plan) are
evaluated per row.

Writes benchmarks/results/certify.json (rewritten after every row). Usage:

    python benchmarks/certify.py [--quick] [--systems NAME ...] [--contacts lcp paper]
        [--samples N] [--paper-samples N] [--time-limit S] [--iterations K]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
from _machine import machine

import sdlcs_jax as sj
from sdlcs_jax import systems
from sdlcs_jax.paper import LCP_VARIANT_TASK

ROOT = Path(__file__).resolve().parents[1]
UNIFORM_SEED = 5_000_011  # the uniform plan's evaluation: neither calibration nor certificate


def one(name, delta, contact, samples, time_limit, iterations, cal_samples, **options) -> tuple:
    """One certify run: `(row, result or None)`; `options` go to `sj.certify`."""
    task_options = LCP_VARIANT_TASK.get(name, {}) if contact == "lcp" else {}
    system, task = systems.get(name, delta, **task_options)
    feedback = options.get("feedback", "none")
    t, c = time.perf_counter(), time.process_time()
    try:
        res = sj.certify(
            system,
            task,
            contact=contact,
            time_limit=time_limit,
            iterations=iterations,
            calibration_samples=cal_samples,
            certificate_samples=samples,
            **options,
        )
    except sj.PlanningError as exc:
        row = {"system": name, "delta": delta, "contact": contact, "feedback": feedback}
        return {**row, "error": str(exc)[:300]}, None
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    uni = sj.verify(res.uniform, samples, seed=UNIFORM_SEED, progress=False)
    cert = res.certificate
    planner_s = sum(h.seconds for h in res.history)
    p = cert.probability
    row = {
        "system": name,
        "delta": delta,
        "contact": contact,
        "feedback": feedback,
        "options": {
            k: v for k, v in options.items() if k not in ("starts", "uniform", "warm_start")
        },
        "chained": bool(options.get("starts")),
        "uniform": {
            "objective": res.uniform.objective,
            "status": res.uniform.status,
            "probability": uni.probability,
            "ci": list(uni.ci),
            "p_over_delta": uni.probability / delta,
        },
        "certified": {
            "objective": res.plan.objective,
            "status": res.plan.status,
            "verdict": cert.verdict,
            "probability": p,
            "ci": list(cert.interval),
            "p_over_delta": p / delta,
            "iterations": cert.iterations,
            "stop_reason": res.stop_reason,
            "binding_rows": res.plan.settings["certify"]["binding_rows"],
            "scale_capped": res.plan.settings["certify"]["scale_capped"],
            "history": [h.record() for h in res.history],
        },
        "samples": samples,
        "wall_s": wall,
        "cpu_s": cpu,
        "planner_s": planner_s,
        "loop_s": wall - planner_s,
    }
    row["targets"] = {
        "upper_le_delta": cert.interval[1] <= delta,
        "p_ge_half_delta": p >= 0.5 * delta,
        "cost_le_uniform": res.plan.objective <= res.uniform.objective * (1 + 1e-9),
        "wall_le_60s": wall <= 60.0,
    }
    return row, res


def table(path: str) -> str:
    """The markdown table of a results file (docs/certify.md)."""
    data = json.loads(Path(path).read_text())
    lines = [
        "| system | Delta | contact | policy | uniform J | uniform P [95 % CI] | certified J | "
        "certified P [95 % CI] | P/Delta | J vs open-loop certified | runs (stop) | "
        "wall / CPU s | targets missed |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    names = {
        "upper_le_delta": "upper > Delta",
        "p_ge_half_delta": "P < Delta/2",
        "cost_le_uniform": "cost > uniform",
        "wall_le_60s": "> 60 s",
    }
    for r in data["runs"]:
        head = f"| {r['system']} | {r['delta']:g} | {r['contact']} | {r.get('feedback', 'none')} |"
        if "error" in r:
            lines.append(f"{head} error: {r['error'][:60]} |||||||||")
            continue
        u, c = r["uniform"], r["certified"]
        missed = [v for k, v in names.items() if not r["targets"][k]]
        if not r["targets"]["cost_le_uniform"] and u["ci"][0] > r["delta"]:
            missed[missed.index("cost > uniform")] = "cost > uniform (which breaks its promise)"
        if not r["targets"]["p_ge_half_delta"] and c.get("scale_capped"):
            missed.append("(cannot bind)")
        ol = r.get("open_loop_certified")
        vs = f"{c['objective'] / ol['objective'] - 1:+.1%}" if ol else "-"
        wall = f"{r['wall_s']:.0f} / {r['cpu_s']:.0f}"
        if "uniform_planner_s" in r:
            wall += f" (+{r['uniform_planner_s']:.0f})"
        lines.append(
            f"{head} {u['objective']:.4g} | "
            f"{u['probability']:.3g} [{u['ci'][0]:.3g}, {u['ci'][1]:.3g}] | "
            f"{c['objective']:.4g} | {c['verdict']} {c['probability']:.3g} "
            f"[{c['ci'][0]:.3g}, {c['ci'][1]:.3g}] | {c['p_over_delta']:.2f} | {vs} | "
            f"{c['iterations']} ({c['stop_reason']}) | {wall} | {', '.join(missed) or '-'} |"
        )
    return "\n".join(lines)


def main() -> None:
    sj.use_host_devices()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two pairs, lcp, 1e5 samples")
    ap.add_argument("--systems", nargs="+", default=list(systems.names()))
    ap.add_argument("--contacts", nargs="+", default=["lcp", "paper"])
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--paper-samples", type=int, default=None, help="default: --samples")
    ap.add_argument("--calibration-samples", type=int, default=50_000)
    ap.add_argument("--time-limit", type=float, default=20.0)
    ap.add_argument("--iterations", type=int, default=8)
    ap.add_argument("--deltas", nargs="+", type=float, default=None, help="only these Deltas")
    ap.add_argument("--first-point", choices=["solver", "erm"], default="erm")
    ap.add_argument("--replan", choices=["miqp", "modes"], default="modes")
    ap.add_argument(
        "--chain",
        nargs="*",
        default=list(systems.names()),
        help="systems whose Deltas are certified from the smallest up, each starting from the "
        "previous Delta's plans (default: every system)",
    )
    ap.add_argument("--feedback", nargs="*", default=["lqr"], help="'lqr': a feedback row too")
    ap.add_argument("--feedback-contacts", nargs="+", default=["lcp"])
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "certify.json"))
    ap.add_argument("--table", action="store_true", help="print the table of --out and exit")
    args = ap.parse_args()
    if args.table:
        print(table(args.out))
        return
    pairs = [(n, d) for n in args.systems for d in systems.benchmark(n).paper_deltas]
    if args.deltas:
        pairs = [(n, d) for n, d in pairs if d in args.deltas]
    contacts = args.contacts
    if args.quick:
        pairs = [("cartpole_softwalls", 0.1), ("sliding_box", 0.1)]
        contacts, args.samples, args.iterations, args.time_limit = ["lcp"], 100_000, 3, 10.0
        args.out = str(Path(args.out).with_name("certify_quick.json"))
    options = {"first_point": args.first_point, "replan": args.replan}
    out = {
        "machine": machine(jax=jax.__version__),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "settings": {
            "time_limit": args.time_limit,
            "iterations": args.iterations,
            "calibration_samples": args.calibration_samples,
            "confidence": 0.95,
            "method": "clopper_pearson",
            **options,
            "chain": args.chain,
            "feedback": args.feedback,
        },
        "runs": [],
    }

    def record(r: dict) -> None:
        out["runs"].append(r)
        head = f"{r['system']:20s} {r['delta']:<6g} {r['contact']:<5} {r['feedback']:<4}"
        if "error" in r:
            print(f"{head} ERROR {r['error'][:80]}", flush=True)
        else:
            u, c = r["uniform"], r["certified"]
            print(
                f"{head} uniform J {u['objective']:.4g} P {u['probability']:.3g} | certified "
                f"{c['verdict']} J {c['objective']:.4g} P {c['probability']:.3g} "
                f"[{c['ci'][0]:.3g}, {c['ci'][1]:.3g}] P/D {c['p_over_delta']:.2f} it "
                f"{c['iterations']} ({c['stop_reason']}) {r['wall_s']:.0f} s wall "
                f"{r['cpu_s']:.0f} s CPU",
                flush=True,
            )
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(out, indent=1) + "\n")

    for contact in contacts:
        samples = args.paper_samples if contact == "paper" and args.paper_samples else args.samples
        for name in dict.fromkeys(n for n, _ in pairs):
            deltas = [d for n, d in pairs if n == name]
            chain = name in args.chain
            if chain:  # the smallest Delta first: its plans are feasible at the larger ones
                deltas = sorted(deltas)
            prev_uniform, prev_plan = None, None
            for delta in deltas:
                extra: dict = {}
                if chain and prev_uniform is not None:
                    extra = {"warm_start": prev_uniform, "starts": [prev_plan]}
                common = (name, delta, contact, samples, args.time_limit, args.iterations)
                r, res = one(*common, args.calibration_samples, **options, **extra)
                record(r)
                if res is None:
                    continue
                prev_uniform, prev_plan = res.uniform, res.plan
                if "lqr" in args.feedback and contact in args.feedback_contacts:
                    # the same uniform plan (not planned again), the open-loop certified plan's
                    # modes as a candidate; compared with the open-loop certified plan
                    fb, _ = one(
                        *common,
                        args.calibration_samples,
                        **options,
                        feedback="lqr",
                        uniform=res.uniform,
                        starts=[res.plan],
                    )
                    if "error" not in fb:
                        fb["open_loop_certified"] = {
                            "objective": res.plan.objective,
                            "verdict": res.certificate.verdict,
                            "probability": res.certificate.probability,
                        }
                        fb["uniform_planner_s"] = r["certified"]["history"][0]["seconds"]
                    record(fb)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
