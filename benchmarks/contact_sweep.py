"""The paper's Tables I-III under non-exact contact models: a sweep of the contact margin and of
the constraint-force mixing over the stored paper-form MIQPCC plans (verify/plans), and the
model that best matches each table's MIQPCC column.

For each system and each model of the grid, every stored `<system>_miqpcc_d<Delta>.json` plan
(the paper's contact form) is verified on all constraints with the same samples (common random
numbers: the same seed, the plan's own key) and compared with the paper's 1000-sample values;
the best match minimises the root-mean-square difference over the table's Deltas. The exact
model is the first row of every table (the verdicts CI checks); the sweep is a measurement of
what the paper's simulator could have been, not a verdict.

Writes benchmarks/results/contact_sweep.json and prints Markdown tables. Usage:

    python benchmarks/contact_sweep.py [--quick] [--samples N] [--out PATH]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import jax
from _machine import machine

import sdlcs_jax as sj
from sdlcs_jax import systems
from sdlcs_jax.paper import PAPER_RESULTS, plan_filename

ROOT = Path(__file__).resolve().parents[1]

#: Margins as multiples of each system's epsilon (on every channel; for the dual manipulators
#: also on the two arm contacts alone), and cfm values (absolute, in F's units; the soft
#: walls' and arms' F_ii are 0.1 and 0.01, the friction channels' 0 and 1).
MARGIN_FRACTIONS = (0.5, 0.6, 0.7, 0.75, 0.8, 0.9, 1.0)
CFMS = (1e-3, 1e-2, 0.1)
QUICK_MARGIN_FRACTIONS = (0.5, 0.75, 1.0)
QUICK_CFMS = (1e-3, 0.1)


def grid(name: str, quick: bool) -> list[str]:
    _, task = systems.get(name)
    eps = task.epsilon
    fractions = QUICK_MARGIN_FRACTIONS if quick else MARGIN_FRACTIONS
    models = ["exact"] + [f"margin:{f * eps:.6g}" for f in fractions]
    if name == "dual_manipulators":  # the arm contacts alone (the friction channels exact)
        models += [f"margin:{f * eps:.6g},{f * eps:.6g},0,0,0" for f in fractions[::3]]
    models += [f"regularised:{c:g}" for c in (QUICK_CFMS if quick else CFMS)]
    return models


def sweep(name: str, samples: int, seed: int, quick: bool) -> dict:
    paper = PAPER_RESULTS[name]["miqpcc"]
    deltas = sorted(paper, reverse=True)
    plans = {
        d: sj.load_plan(ROOT / "verify" / "plans" / plan_filename(name, "miqpcc", d))
        for d in deltas
    }
    rows = []
    for model in grid(name, quick):
        t0 = time.perf_counter()
        got = {}
        for d in deltas:
            r = sj.verify(plans[d], samples, seed, contact_model=model, progress=False)
            got[str(d)] = {"p": r.probability, "ci": list(r.ci), "replay_max_dev": r.replay_max_dev}
        rms = math.sqrt(sum((got[str(d)]["p"] - paper[d]) ** 2 for d in deltas) / len(deltas))
        rows.append(
            {
                "model": model,
                "obtained": got,
                "rms_to_paper": rms,
                "wall_s": time.perf_counter() - t0,
            }
        )
        print(
            f"{name:20s} {model:32s} rms {rms:.3f}  "
            + " ".join(f"{got[str(d)]['p']:.3f}" for d in deltas),
            flush=True,
        )
    non_exact = [r for r in rows if r["model"] != "exact"]
    best = min(non_exact, key=lambda r: r["rms_to_paper"])
    return {
        "deltas": deltas,
        "paper": {str(d): paper[d] for d in deltas},
        "epsilon": systems.get(name)[1].epsilon,
        "rows": rows,
        "best": best["model"],
        "best_rms": best["rms_to_paper"],
    }


def markdown(data: dict) -> str:
    out = []
    for name, s in data["systems"].items():
        ds = s["deltas"]
        out.append(
            f"#### {name}: MIQPCC (paper's contact form), P(violation) on all constraints, "
            f"{data['samples']:,} samples, seed {data['seed']}"
        )
        out.append("")
        out.append(
            "| contact model | " + " | ".join(f"Delta = {d:g}" for d in ds) + " | RMS to paper |"
        )
        out.append("|---" * (len(ds) + 2) + "|")
        out.append(
            "| paper (1000 samples) | "
            + " | ".join(f"{s['paper'][str(d)]:.3f}" for d in ds)
            + " | |"
        )
        for r in s["rows"]:
            mark = " **(best)**" if r["model"] == s["best"] else ""
            cells = " | ".join(f"{r['obtained'][str(d)]['p']:.3f}" for d in ds)
            out.append(f"| `{r['model']}`{mark} | {cells} | {r['rms_to_paper']:.3f} |")
        out.append("")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--samples", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--systems", nargs="+", default=["cartpole_softwalls", "dual_manipulators", "sliding_box"]
    )
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "contact_sweep.json"))
    args = ap.parse_args()
    samples = args.samples or (4096 if args.quick else 10_000)
    data = {
        "machine": machine(jax=jax.__version__, sdlcs_jax=sj.__version__),
        "samples": samples,
        "seed": args.seed,
        "note": "paper-form MIQPCC plans of verify/plans; best = least RMS to the paper's "
        "1000-sample values over the table's Deltas, among the non-exact models",
        "systems": {name: sweep(name, samples, args.seed, args.quick) for name in args.systems},
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(data, indent=2) + "\n")
    print(markdown(data))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
