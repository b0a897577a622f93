"""Wall time of `sdlcs report verify/plans -o DIR`: a baseline revision against this tree.

Both run in fresh processes, alternated, in the same run (the machine is shared: only the
ratio measured here means anything). The baseline's source is taken from git (`--baseline`,
default: the commit before the report was sped up). Also times each page figure of a few
plans in this process (drawing and PNG encoding), to say where a page's time goes.

    python benchmarks/report_time.py            # every stored plan, 1e5 samples (the issue's)
    python benchmarks/report_time.py --quick    # 8 plans, 2e4 samples, for development

Writes benchmarks/results/report_time.json (report_time_quick.json with --quick).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

BASELINE = "2f9fa27"  # main before figures were reused across pages (issue 19, second stop)
RUN = "import sys; from sdlcs_jax._cli import main; sys.exit(main(sys.argv[1:]))"


def _source(ref: str, into: Path) -> Path:
    """The `src` tree of git revision `ref`, unpacked under `into`."""
    data = subprocess.run(
        ["git", "-C", str(ROOT), "archive", "--format=tar", ref, "src"],
        check=True,
        capture_output=True,
    ).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(into, filter="data")
    return into / "src"


def _cpu_children() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _time_report(src: Path, plans: list[Path], samples: int, out: Path) -> tuple[float, float]:
    """(wall, CPU) seconds of one `sdlcs report` in a fresh process. On a loaded machine
    the CPU time (user + system, all threads) is the steadier of the two."""
    shutil.rmtree(out, ignore_errors=True)
    env = dict(os.environ, PYTHONPATH=str(src))
    argv = [sys.executable, "-c", RUN, "report", *map(str, plans), "-o", str(out)]
    t, cpu = time.perf_counter(), _cpu_children()
    subprocess.run([*argv, "--samples", str(samples), "--quiet"], check=True, env=env)
    wall, cpu = time.perf_counter() - t, _cpu_children() - cpu
    assert (out / "index.html").is_file()
    return wall, cpu


def _figure_times(plans: list[Path], samples: int) -> dict:
    """Per figure: CPU seconds to draw and encode one PNG (this tree, in this process)."""
    import sdlcs_jax as sj
    from sdlcs_jax._report import _data, _figures

    out: dict[str, list[float]] = {f.name: [] for f in _figures.PAGE_FIGURES}
    canvases = _figures.Canvases()  # as the report draws: each layout's figure reused
    for path in plans:
        plan = sj.load_plan(path)
        report = sj.verify(plan, samples, 0, progress=False, **sj.report_sampling(samples))
        view = _data.plan_view(path.stem, plan, report, str(path))
        for spec in _figures.PAGE_FIGURES:
            t = time.process_time()
            _figures.save(spec.draw(view, canvases), io.BytesIO())
            out[spec.name].append(time.process_time() - t)
    return {k: {"median_cpu_s": statistics.median(v), "plans": len(v)} for k, v in out.items()}


def _result(args, plans, samples: int, walls: dict, cpus: dict, figures: dict | None) -> dict:
    med = {k: statistics.median(v) for k, v in walls.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpus.items()}
    return {
        "benchmark": "sdlcs report verify/plans -o DIR (fresh process each run, wall and CPU)",
        "machine": machine(),
        "plans": len(plans),
        "samples": samples,
        "repeats": len(walls["current"]),
        "baseline_revision": args.baseline,
        "baseline_wall_s": walls["baseline"],
        "current_wall_s": walls["current"],
        "baseline_cpu_s": cpus["baseline"],
        "current_cpu_s": cpus["current"],
        "median_wall_s": med,
        "median_cpu_s": med_cpu,
        "speedup_wall_median": med["baseline"] / med["current"],
        "speedup_cpu_median": med_cpu["baseline"] / med_cpu["current"],
        "target_s": 60,
        "figure_draw_and_png_s_current": figures,
    }


def _write(dest: Path, result: dict) -> None:
    dest.write_text(json.dumps(result, indent=1) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="8 plans, 2e4 samples, one repeat")
    ap.add_argument("--baseline", default=BASELINE, help=f"git revision (default {BASELINE})")
    ap.add_argument("--repeats", type=int, default=None, help="alternated runs of each")
    args = ap.parse_args()
    plans = sorted((ROOT / "verify" / "plans").glob("*.json"))
    samples = 100_000
    if args.quick:
        plans, samples = plans[::5][:8], 20_000
    repeats = args.repeats or 1
    current = ROOT / "src"
    walls: dict[str, list[float]] = {"baseline": [], "current": []}
    cpus: dict[str, list[float]] = {"baseline": [], "current": []}
    name = "report_time_quick.json" if args.quick else "report_time.json"
    dest = ROOT / "benchmarks" / "results" / name
    with tempfile.TemporaryDirectory() as tmp:
        old = _source(args.baseline, Path(tmp) / "baseline")
        for _ in range(repeats):
            for arm, src in (("baseline", old), ("current", current)):
                wall, cpu = _time_report(src, plans, samples, Path(tmp) / f"report-{arm}")
                walls[arm].append(wall)
                cpus[arm].append(cpu)
                print(f"{arm}: {wall:.1f} s wall, {cpu:.1f} s CPU", flush=True)
            # written after every pair: on a loaded machine a long run may be cut short
            _write(dest, _result(args, plans, samples, walls, cpus, None))
    figures = _figure_times(plans[:4], min(samples, 20_000))  # one system: layouts reused
    result = _result(args, plans, samples, walls, cpus, figures)
    _write(dest, result)
    base, cur = (statistics.median(walls[k]) for k in ("baseline", "current"))
    keys = ("baseline_wall_s", "current_wall_s", "baseline_cpu_s", "current_cpu_s")
    print(json.dumps({k: result[k] for k in keys}))
    print(f"speedup {base / cur:.2f}x; wrote {dest}")


if __name__ == "__main__":
    main()
